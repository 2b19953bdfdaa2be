"""Identification on the emulator, run as a user runs it (``flexrt identify``), against the emulated arm's truth.

    python benchmarks/identify_bench.py [--config config/default.yaml] [--runs 5] [--out runs/ident-bench]
        [--page docs/results/commissioning.md]

Runs ``flexrt identify CONFIG --out OUT/run<i>`` ``--runs`` times, one after the other, and prints one line per
run (:func:`identify_table`): each parameter's error against the truth the emulator plays (the config's plant
with its ``perturbation``: :func:`truth`), its wall time and how many excitation runs it took (a host stall ends
one and the command runs another), from the run's ``identify.json``. Under the table (:func:`identify_summary`):
in how many runs every parameter was reported identified, the relative std, the excitation used and the fits.
``--page`` writes both as the results page's ``identify`` block (:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_page import (  # noqa: E402 - the benchmarks folder is not a package
    ROOT,
    block,
    command_line,
    load_average,
    machine,
    publish,
)

sys.path.insert(0, str(ROOT))
from flexrt.config import load_config  # noqa: E402

PARAMS = ("I", "J", "K", "MgL", "a1", "a2")


def truth(config: Path) -> dict[str, float]:
    """The emulated arm's parameters: the config's plant, I, J, K and MgL times (1 + ``plant.perturbation``)."""
    plant = load_config(config).plant
    p = plant.perturbation
    nominal = {"I": plant.I, "J": plant.J, "K": plant.K, "MgL": plant.M * plant.g * plant.L, "a1": plant.a1,
               "a2": plant.a2}
    return {k: v * (1.0 + float(p.get(k, 0.0))) for k, v in nominal.items()}


def _range(values: list[float], digits: int, unit: str = "") -> str:
    if not values:
        return "-"
    lo, hi = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return (lo if lo == hi else f"{lo}-{hi}") + unit


def identify_table(runs: list[tuple[dict[str, Any], float]], true: dict[str, float]) -> str:
    """One line per run: (its ``identify.json``, its wall time [s]); each parameter's error against ``true``."""
    lines = ["| run | " + " | ".join(PARAMS) + " | wall |", "|---|" + "---|" * (len(PARAMS) + 1)]
    for i, (ident, wall) in enumerate(runs, 1):
        params = ident.get("parameters") or {}
        cells = [f"{100 * (params[k]['value'] / true[k] - 1):+.2f} %" if k in params and k in true else "-"
                 for k in PARAMS]
        exc = ident.get("excitation") or {}
        used, planned = exc.get("seconds_used"), exc.get("seconds_planned")
        took = f"{exc.get('runs', '?')} run{'s' if exc.get('runs') != 1 else ''}"
        if used is not None and planned is not None and used < planned:
            took += f", {used:.1f} of {planned:g} s used"
        lines.append(f"| {i} | " + " | ".join(cells) + f" | {wall:.1f} s ({took}) |")
    return "\n".join(lines)


def _relative_std(idents: list[dict[str, Any]], name: str) -> list[float]:
    """Parameter ``name``'s relative std [%] in each run that reports it."""
    return [100 * i["parameters"][name]["relative_std"] for i in idents if name in (i.get("parameters") or {})]


def identify_summary(runs: list[tuple[dict[str, Any], float]]) -> str:
    """The line under the table: runs with every parameter identified, relative std per parameter, excitation,
    link range and fits, each as its range over the runs."""
    idents = [i for i, _ in runs]
    if not idents:
        return "No run."
    every = sum(1 for i in idents if i.get("identified") and all(
        (i.get("parameters") or {}).get(k, {}).get("confidence") == "identified" for k in PARAMS))
    std = ", ".join(f"{k} {_range(_relative_std(idents, k), 2, ' %')}" for k in PARAMS)
    used = [i["excitation"]["seconds_used"] for i in idents if (i.get("excitation") or {}).get("seconds_used")]
    rate = next(((i.get("excitation") or {}).get("rate_hz") for i in idents), None)
    lo = [i["link_range_rad"][0] for i in idents if i.get("link_range_rad")]
    hi = [i["link_range_rad"][1] for i in idents if i.get("link_range_rad")]
    fit_d = [i["validation"]["fit_deflection_percent"] for i in idents if i.get("validation")]
    fit_m = [i["validation"]["fit_motor_torque_percent"] for i in idents if i.get("validation")]
    link = f"[{min(lo):.2f}, {max(hi):.2f}] rad" if lo and hi else "-"
    return (f"Every parameter reported identified in {every} of {len(idents)} runs; relative std {std}; "
            f"{_range(used, 1, ' s')} of excitation used"
            + (f" at {rate / 1000:g} kHz" if rate else "")
            + f"; the link within {link}; held-out fit: deflection {_range(fit_d, 0, ' %')}, motor torque "
            f"{_range(fit_m, 0, ' %')}.")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=Path("config/default.yaml"))
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "ident-bench")
    p.add_argument("--page", type=Path, help="write the table into this results page's 'identify' block")
    args = p.parse_args(argv)
    start = load_average()
    true = truth(ROOT / args.config)
    runs: list[tuple[dict[str, Any], float]] = []
    code = 0
    for i in range(args.runs):
        out = args.out / f"run{i + 1}"
        t0 = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "flexrt", "identify", str(args.config), "--out", str(out)],
                             cwd=ROOT, capture_output=True, text=True)
        wall = time.monotonic() - t0
        path = ROOT / out / "identify.json"
        if not path.exists():
            lines = (res.stderr or res.stdout).strip().splitlines()
            print(f"identify run {i + 1}: exit {res.returncode}: {lines[-1] if lines else 'no output'}",
                  file=sys.stderr)
            code = 1
            continue
        runs.append((json.loads(path.read_text()), wall))
        print(f"identify run {i + 1}: exit {res.returncode}, {wall:.1f} s", file=sys.stderr, flush=True)
    table, after = identify_table(runs, true), identify_summary(runs)
    print(table)
    print(after)
    if args.page is not None:
        text = block(table, command_line("benchmarks/identify_bench.py", argv), machine((start, load_average())),
                     after)
        if not publish(args.page, "identify", text, "identify_bench"):
            return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
