"""flexrt check's margins at the ends of the plant's ranges: computed without an exception (a figure may say unstable),
as the radii are for every range end (tests/config/test_bounds.py)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flexrt.config import from_mapping
from flexrt.config.bounds import range_of
from flexrt.sim.margins_report import controller_margins
from tests.config.test_bounds import _default, _set


@pytest.mark.parametrize("path", ["plant.I", "plant.J", "plant.K", "plant.torque_gain"])
def test_margins_at_range_ends(root: Path, path: str) -> None:
    data = _default(root)
    cfg0 = from_mapping(data)
    lo, hi = range_of(path).ends(cfg0)
    rng = range_of(path)
    ends = [lo * (1 + 1e-6) if rng.lo_open else lo, hi]
    data["controllers"] = {"design_a": data["controllers"]["design_a"]}
    data["hil"]["controller"] = "design_a"
    for end in ends:
        cfg = from_mapping(_set(data, path, end if end > 0 else 1e-9))
        m = controller_margins(cfg, "design_a")
        for plant in ("nominal", "true", "worst_corner"):
            r = m["margins"][plant]["radius"]
            assert r > 0 and (math.isfinite(r) or r == math.inf), (path, end, plant)
        assert len(m["requirements"]) == 5
