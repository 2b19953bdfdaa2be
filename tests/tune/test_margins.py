"""flexrt tune holds a design to the config's margins: section (R1-R5, on by default): each requirement is one of the
trial's constraints, with the value flexrt.sim.robustness gives, a design that misses one is infeasible and not
simulated, and the report says which requirements were asked."""

from __future__ import annotations

import json
import math
from pathlib import Path

import yaml

from flexrt.config import load_config
from flexrt.sim.robustness import describe, requirements
from tests.tune.conftest import TINY, trials_of, tune_here

STUDY = "default-design_a"


def _config(root: Path, tmp_path: Path, margins: dict[str, object] | None) -> Path:
    data = yaml.safe_load((root / "config" / "default.yaml").read_text())
    data.update({k: v for k, v in TINY.items() if k != "margins"})
    if margins is not None:
        data["margins"] = margins
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_with_the_default_margins_design_a_is_infeasible_on_each_of_r1_to_r5(root: Path, tmp_path: Path) -> None:
    cfg_path = _config(root, tmp_path, None)
    out = tmp_path / "out"
    code, _, err = tune_here(cfg_path, "--trials", "2", "--out", str(out), "--seed", "11")
    assert code == 1 and "no feasible design in the study yet" in err and "margins:" in err, err
    first = min(trials_of(str(out / "study.log"), STUDY), key=lambda t: t.number)
    assert first.params["k1"] == 53.1  # trial 0 is design A itself
    want = {r.name: r.value for r in requirements(load_config(cfg_path), "design_a")}
    assert set(want) == {"R1", "R2", "R3", "R4", "R5"} and all(v > 0 for v in want.values())
    for name, value in want.items():
        assert math.isclose(first.constraints[name], value, rel_tol=1e-9), name
    ev = first.user_attrs["eval"]
    assert ev["rms_e1"] == math.inf and ev["diverged"] == -1  # missed margins: not simulated


def test_a_relaxed_margins_section_is_what_the_study_holds_designs_to(root: Path, tmp_path: Path) -> None:
    relaxed = {"gain_nominal": None, "gain_corners": None, "delay_periods": None, "min_damping": 0.05,
               "wide_spread": None, "drive_train": None}
    cfg_path = _config(root, tmp_path, relaxed)
    out = tmp_path / "out"
    code, _, err = tune_here(cfg_path, "--trials", "2", "--out", str(out), "--seed", "11")
    assert code == 0, err
    first = min(trials_of(str(out / "study.log"), STUDY), key=lambda t: t.number)
    assert set(first.constraints) == {"observer_radius", "radius_nominal", "radius_worst", "diverged", "R3"}
    assert first.constraints["R3"] < 0  # design A's least damping 0.061 is above 0.05: feasible
    summary = json.loads((out / "study.json").read_text())
    assert summary["margins"] == describe(load_config(cfg_path).margins) == [
        "R3 every closed-loop mode at zeta >= 0.05"]
