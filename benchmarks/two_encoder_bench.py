"""The two-encoder configs on the bench, run as a user runs them (``flexrt hil CONFIG``), into the results page.

    python benchmarks/two_encoder_bench.py [--configs config/two_encoder.yaml config/two_encoder_500hz.yaml]
        [--runs 2] [--duration 20] [--out runs/two-encoder-bench] [--page docs/results/bench.md]

Runs ``flexrt hil CONFIG --duration D --out OUT/<config>-<i>`` ``--runs`` times per config, one after the other,
each shipped config as it is (its own rate, controller and stamps), and prints one line per run
(:func:`encoder_table`): how it ended, missed samples, RMS e1 bench / offline, and the bench / offline ratios of
the torque TV and the estimate errors (the run folder's ``metrics.json`` and ``timing.json``), and the
sample-to-command p50 / p99. A run a host stall ended is a line of the table too, with its end. ``--page`` writes
the table as the results page's ``two-encoder`` block (:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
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

CONFIGS = (Path("config/two_encoder.yaml"), Path("config/two_encoder_500hz.yaml"))
RATIOS = ("tv_tau", "rms_err_x2", "rms_err_x4", "rms_err_lumped_d")


def run_figures(run: Path) -> dict[str, Any]:
    """What the table shows of run folder ``run``: its end, missed fraction, sample-to-command, RMS e1 bench /
    offline and the ratios of :data:`RATIOS` (None where the run folder lacks the file)."""
    timing = _json(run / "timing.json") or {}
    metrics = _json(run / "metrics.json") or {}
    bench = next(iter((metrics.get("controllers") or {}).values()), {})
    off = next(iter((metrics.get("offline") or {}).values()), {})
    cmp = metrics.get("comparison") or {}
    s2c = timing.get("sample_to_command_us") or {}
    return {"end": "completed" if timing.get("completed") else str(timing.get("end") or timing.get("error")
                                                                     or "no timing.json"),
            "missed_fraction": timing.get("missed_fraction"), "s2c_p50": s2c.get("p50"), "s2c_p99": s2c.get("p99"),
            "rms_bench": cmp.get("rms_e1_bench"), "rms_offline": cmp.get("rms_e1_offline"),
            "rel": cmp.get("rms_e1_relative_difference"),
            "ratios": {k: bench[k] / off[k] for k in RATIOS if bench.get(k) and off.get(k)}}


def _json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None


def _x(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}x"


def encoder_table(rows: list[tuple[str, dict[str, Any]]], duration: float) -> str:
    """One line per run: (the config as the command names it, :func:`run_figures` of the run)."""
    lines = ["| command | end | missed | RMS e1 bench / offline [mrad] | torque TV | estimate errors x2 / x4 / lumped "
             "| sample-to-command p50 / p99 [us] |", "|---|---|---|---|---|---|---|"]
    previous = None
    for config, f in rows:
        cmd = "same, again" if config == previous else f"`flexrt hil {config} --duration {duration:g}`"
        previous = config
        missed = "-" if f["missed_fraction"] is None else f"{100 * f['missed_fraction']:.2f} %"
        rms = "-" if f["rms_bench"] is None or f["rms_offline"] is None else (
            f"{1e3 * f['rms_bench']:.3f} / {1e3 * f['rms_offline']:.3f}"
            + ("" if f["rel"] is None else f" (**{100 * f['rel']:+.1f} %**)"))
        r = f["ratios"]
        est = " / ".join(_x(r.get(k)) for k in ("rms_err_x2", "rms_err_x4", "rms_err_lumped_d"))
        s2c = "-" if f["s2c_p50"] is None else f"{f['s2c_p50']:.0f} / {f['s2c_p99']:.0f}"
        end = f["end"].replace("|", "\\|")
        lines.append(f"| {cmd} | {end} | {missed} | {rms} | {_x(r.get('tv_tau'))} | {est} | {s2c} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--configs", type=Path, nargs="+", default=list(CONFIGS))
    p.add_argument("--runs", type=int, default=2, help="benches in a row per config")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of control per run")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "two-encoder-bench")
    p.add_argument("--page", type=Path, help="write the table into this results page's 'two-encoder' block")
    args = p.parse_args(argv)
    start = load_average()
    rows: list[tuple[str, dict[str, Any]]] = []
    for config in args.configs:
        for i in range(args.runs):
            out = args.out / f"{config.stem}-{i + 1}"
            res = subprocess.run([sys.executable, "-m", "flexrt", "hil", str(config), "--duration",
                                  f"{args.duration:g}", "--out", str(out)], cwd=ROOT, capture_output=True, text=True)
            f = run_figures(ROOT / out)
            if f["end"] == "no timing.json":
                lines = (res.stderr or res.stdout).strip().splitlines()
                f["end"] = f"exit {res.returncode}: {lines[-1] if lines else 'no output'}"
            print(f"{config} run {i + 1}: {f['end']}", file=sys.stderr, flush=True)
            rows.append((str(config), f))
    table = encoder_table(rows, args.duration)
    print(table)
    if args.page is not None:
        text = block(table, command_line("benchmarks/two_encoder_bench.py", argv), machine((start, load_average())))
        if not publish(args.page, "two-encoder", text, "two_encoder_bench"):
            return 2
    return 0 if all(f["end"] == "completed" for _, f in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
