"""``flexrt check CONFIG``: validate, then report each controller's linearised stability."""

from __future__ import annotations

import argparse
import json
from typing import Any

from flexrt.config import load_config


def register(sub: Any) -> None:
    p = sub.add_parser("check", help="validate CONFIG and report observer / closed-loop spectral radii")
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    from flexrt.sim.stability import check  # once the input is valid (commands/__init__.py)

    report = check(cfg)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"flexrt check: {args.config} is valid; {cfg.rate_hz:g} Hz, linearised about the origin "
          "(frictionless, switching term excluded)")
    print(f"{'controller':<14} {'kind':<17} {'observer':>9} {'loop nom':>9} {'loop worst':>11}  verdict")
    for name, r in report["controllers"].items():
        cl = r["closed_loop_radius"]
        verdict = "stable" if r["stable"] else "UNSTABLE"
        print(f"{name:<14} {r['kind']:<17} {r['observer_radius']:9.4f} {cl['nominal']:9.4f} "
              f"{cl['worst_corner']:11.4f}  {verdict}")
    print("spectral radii of the sampled systems; < 1 is stable; worst over the 16 +/-15 % corners of I, J, K, MgL")
    return 0
