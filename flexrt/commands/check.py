"""``flexrt check CONFIG``: validate, then report each controller's linearised stability and margins."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from flexrt.config import load_config


def register(sub: Any) -> None:
    p = sub.add_parser("check", help="validate CONFIG and report observer / closed-loop spectral radii and margins")
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--no-margins", action="store_true", help="radii only (no margins, no R1-R5)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if cfg.drive.eds and not Path(cfg.drive.eds).is_file():  # the user's file: bring-up reads it, check does not
        print(f"flexrt check: note: drive.eds: no such file: {cfg.drive.eds} (run, hil and probe need it)",
              file=sys.stderr)
    from flexrt.sim.stability import check  # once the input is valid (commands/__init__.py)

    report = check(cfg, margins=not args.no_margins)
    missed = [n for n, r in report["controllers"].items() if r.get("require_margins") and not r["meets_requirements"]]
    if args.json:
        print(json.dumps(_finite(report), indent=2, allow_nan=False))
    else:
        _table(args.config, cfg.rate_hz, report)
    if missed:
        failed = "; ".join(f"{n}: " + ", ".join(f"{q['name']} ({q['where']})" for q in report["controllers"][n]
                                                  ["requirements"] if not q["met"]) for n in missed)
        print(f"flexrt check: margins missed by controllers that require them: {failed}", file=sys.stderr)
        return 1
    return 0


def _finite(v: Any) -> Any:
    """JSON has no infinity: +/-inf as the strings "inf" / "-inf", NaN as null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def _table(path: str, rate_hz: float, report: dict[str, Any]) -> None:
    print(f"flexrt check: {path} is valid; {rate_hz:g} Hz, linearised about the origin "
          "(frictionless, switching term excluded)")
    print(f"{'controller':<14} {'kind':<17} {'observer':>9} {'loop nom':>9} {'loop worst':>11}  verdict")
    for name, r in report["controllers"].items():
        cl = r["closed_loop_radius"]
        verdict = "stable" if r["stable"] else "UNSTABLE"
        print(f"{name:<14} {r['kind']:<17} {r['observer_radius']:9.4f} {cl['nominal']:9.4f} "
              f"{cl['worst_corner']:11.4f}  {verdict}")
    print("spectral radii of the sampled systems; < 1 is stable; worst over the 16 +/-15 % corners of I, J, K, MgL")
    rows = {n: r for n, r in report["controllers"].items() if "margins" in r}
    if not rows:
        return
    first = next(iter(rows.values()))["margins"]
    print(f"\nmargins (true plant: torque gain {first['true_gain']:g}, delay {first['true_delay']:g} periods): the "
          "stable torque-gain range, the largest true delay, the least-damped mode, Ms and the disk margin")
    print(f"{'controller':<14} {'plant':<13} {'gain down':>10} {'gain up':>9} {'delay':>7}  {'least-damped mode':<20}"
          f" {'Ms':>6}  disk margin")
    for name, r in rows.items():
        m = r["margins"]
        for label, key in (("nominal", "nominal"), ("true plant", "true"), ("worst corner", "worst_corner")):
            print(f"{name if key == 'nominal' else '':<14} {label:<13} {_line(m[key])}")
        ld = m["least_damped_corner"]
        wide = m["wide_corners_stable"]
        print(f"{'':<14} least-damped mode over the corners {ld['frequency_hz']:.1f} Hz zeta {ld['damping']:.3f}; "
              f"+/-30 % corners stable: {wide[0]} of {wide[1]}")
        sim = r["simulated"]
        true = "stable" if sim["true_stable"] else f"UNSTABLE ({sim['true_reason']})"
        print(f"{'':<14} simulated ({sim['duration']:g} s, friction, CAN timing): true plant {true}; "
              f"+/-15 % corners stable {sim['corners_stable'][0]} of {sim['corners_stable'][1]}")
        req = r["requirements"]
        if req:
            ask = "required" if r["require_margins"] else "not required"
            print(f"{'':<14} R1-R5 ({ask}): " + ", ".join(
                f"{q['name']} {'met' if q['met'] else 'MISSED'}" for q in req)
                + "".join(f"\n{'':<16}{q['name']} missed at {q['where']} ({q['what']})" for q in req if not q["met"]))


def _line(m: dict[str, Any]) -> str:
    mode = m["least_damped"]
    modes = f"{mode['frequency_hz']:6.1f} Hz zeta {mode['damping']:.3f}"
    if not m["stable"]:
        return f"{'UNSTABLE':>10} {'':>9} {'':>7}  {modes:<20} (radius {m['radius']:.4f})"
    lo, hi = m["gain_db"]
    s = m["sensitivity"]
    d = m["delay_margin"]
    disk = f"+/-{s['disk_gain_db'][1]:.1f} dB, +/-{s['disk_phase_deg']:.0f} deg"
    return (f"{_db(lo):>10} {_db(hi):>9} {d:7.2f}  {modes:<20} {s['Ms']:6.2f}  {disk}" if math.isfinite(d) else
            f"{_db(lo):>10} {_db(hi):>9} {'>20':>7}  {modes:<20} {s['Ms']:6.2f}  {disk}")


def _db(v: float) -> str:
    return f"{v:+.2f} dB" if math.isfinite(v) else ("none" if v > 0 else "none")
