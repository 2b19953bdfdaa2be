"""The bounds table: every numeric field has its range, each range is what its message says, and a config at any
end of any range loads, simulates and is checked without an error (the ranges are sane, not just finite)."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import types
import typing
import warnings
from pathlib import Path
from typing import Any

import pytest
import yaml

from flexrt.config import RunConfig, from_mapping, to_mapping
from flexrt.config.bounds import BOUNDS, FALLBACK, numeric_fields, range_of
from flexrt.config.sections import ObjectRef
from flexrt.config.tune import TuneConfig
from flexrt.errors import ConfigError

SHORT = {"duration": 0.02, "metrics": {"window": [0.0, 0.02]}}
NOT_SIMULATED = ("duration", "hil.", "supervision.", "realtime.", "metrics.", "emulator.", "drive.sdo",
                 "drive.vendor_id", "drive.product_code", "drive.node_id", "drive.heartbeat", "drive.torque_slope",
                 "drive.quick_stop", "drive.abort_conn", "tune.")


def _patterns(tp: Any, pattern: str = "") -> set[str]:
    """The table patterns of every numeric field the schema can hold (from the type hints alone)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return set().union(*(_patterns(a, pattern) for a in args if a is not type(None)))
    if tp is ObjectRef or tp in (str, bool, Any) or origin is typing.Literal:
        return set()
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        return set().union(*(_patterns(hints[f.name], f"{pattern}.{f.name}".lstrip("."))
                             for f in dataclasses.fields(tp)))
    if origin is dict:
        return _patterns(args[1], f"{pattern}.*")
    if origin is tuple:
        elems = [args[0]] if len(args) == 2 and args[1] is Ellipsis else list(args)
        return set().union(*(_patterns(a, f"{pattern}[*]") for a in elems))
    if tp in (int, float, complex):
        return {pattern}
    raise AssertionError(f"{pattern}: a type the bounds walker does not know: {tp}")


def _general(key: str) -> str:
    return re.sub(r"\[\d+\]", "[*]", key)


def test_every_numeric_field_has_its_range() -> None:
    keys = {_general(k) for k in BOUNDS}  # plant.initial_state[0] .. [3] cover plant.initial_state[*]
    missing = sorted(p for p in _patterns(RunConfig) if p not in keys)
    assert missing == [], f"add a line to BOUNDS in flexrt/config/bounds.py for each of {missing}"


def test_every_line_of_the_table_names_a_field() -> None:
    fields = _patterns(RunConfig) | {"controllers.*.observer.gains.mu1[*]", "controllers.*.observer.gains.mu1[*][*]"}
    assert sorted(k for k in BOUNDS if _general(k) not in fields) == []


def _default(root: Path) -> dict[str, Any]:
    # the tune: section, which default.yaml leaves at its defaults, written out so that _set reaches its list items
    return {"tune": to_mapping(TuneConfig()), **yaml.safe_load((root / "config" / "default.yaml").read_text()),
            **SHORT}


def _set(data: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    data = copy.deepcopy(data)
    parts = re.findall(r"[^.\[\]]+|\[\d+\]", path)
    node: Any = data
    for part in parts[:-1]:
        node = node[int(part[1:-1])] if part.startswith("[") else node.setdefault(part, {})
    last = parts[-1]
    if last.startswith("["):
        node[int(last[1:-1])] = value
    else:
        node[last] = value
    return data


def _ends(path: str, pattern: str, value: Any, cfg: RunConfig) -> list[tuple[Any, Any]]:
    """(an accepted value at each end, a refused value just beyond it) of the field's range."""
    rng = range_of(pattern)
    assert rng is not None
    out = []
    for end, open_, sign in ((rng.ends(cfg)[0], rng.lo_open, 1), (rng.ends(cfg)[1], rng.hi_open, -1)):
        step = max(abs(end) * 1e-6, 1e-9)
        inside, beyond = (end + sign * step, end) if open_ else (end, end - sign * step)
        if isinstance(value, int):
            inside, beyond = (math.ceil(inside), math.floor(beyond)) if sign > 0 else (math.floor(inside),
                                                                                        math.ceil(beyond))
            beyond = beyond if beyond != inside else beyond - sign
        out.append((inside, beyond))
    return out


def _scalar_fields(root: Path) -> list[tuple[str, str, Any]]:
    cfg = from_mapping(_default(root))
    return [(p, pat, v) for p, pat, v in numeric_fields(cfg) if not isinstance(v, complex)]


def test_each_end_is_accepted_and_beyond_it_refused_with_the_range_named(root: Path) -> None:
    data = _default(root)
    cfg = from_mapping(data)
    checked = 0
    for path, pattern, value in _scalar_fields(root):
        if path == "rate_hz":  # the designs' frequencies are bounded by it; its own ends: below
            continue
        for inside, beyond in _ends(path, pattern, value, cfg):
            try:
                from_mapping(_set(data, path, inside))
            except ConfigError as e:  # a consistency check between two fields (window order, time_scale, ...)
                assert not str(e).startswith(f"{path}: must be in"), e
            with pytest.raises(ConfigError, match=re.escape(f"{path}: must be in {range_of(pattern).describe(cfg)}")):
                from_mapping(_set(data, path, beyond))
            checked += 1
    assert checked > 100


def test_a_field_missing_from_the_table_is_still_held_to_the_fallback() -> None:
    assert range_of("hil.some_new_key") is None and FALLBACK == "[-1e9, 1e9]"


@pytest.mark.parametrize("rate", [1.0, 20000.0])
def test_the_rate_ends(root: Path, rate: float) -> None:
    data = {**_default(root), "rate_hz": rate}
    if rate == 1.0:  # 1 Hz holds no 800 rad/s filter
        with pytest.raises(ConfigError, match=r"filter\.wn: must be in \(0, 3\.14159\] rad/s \(nyquist = pi x "):
            from_mapping(data)
    else:
        assert from_mapping(data).rate_hz == rate


def test_every_range_end_simulates_and_is_checked(root: Path) -> None:
    """The ranges are sane: a config at either end of any model, controller or drive range loads, simulates
    (no exception, no numpy warning: a divergence is reported as such) and gets its stability report."""
    from flexrt.sim.closed_loop import simulate
    from flexrt.sim.stability import check

    data = _default(root)
    cfg0 = from_mapping(data)
    failures = []
    for path, pattern, value in _scalar_fields(root):
        if path.startswith(NOT_SIMULATED) or path == "rate_hz":
            continue
        for inside, _ in _ends(path, pattern, value, cfg0):
            try:
                cfg = from_mapping(_set(data, path, inside))
            except ConfigError:
                continue  # refused by a consistency check: nothing to run
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("error")
                    for name in cfg.controllers:
                        simulate(cfg, name)
                    if path.startswith(("controllers.", "plant.")):
                        check(cfg, margins=False)  # the radii (the margins' range ends: test_margins_at_range_ends)
            except Exception as e:  # noqa: BLE001 - collected, so that every failing end is listed
                failures.append(f"{path} = {inside}: {type(e).__name__}: {e}")
    assert failures == []
