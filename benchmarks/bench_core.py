"""Control-core figures: one control step, one 10 s simulation, Monte Carlo 200 x 10 s.

    python benchmarks/bench_core.py [--mc 200] [--page docs/results/performance.md]

``--page`` writes the timing figures (:func:`core_table`) as the results page's ``core`` block
(:mod:`results_page`: date, commit, machine and its load, this command).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexrt.config import load_config  # noqa: E402
from flexrt.control.runtime import build_control_step  # noqa: E402
from flexrt.sim.closed_loop import simulate  # noqa: E402
from flexrt.sim.metrics import trace_metrics  # noqa: E402
from flexrt.sim.montecarlo import run_monte_carlo  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import block, command_line, load_average, machine, publish  # noqa: E402


def core_table(steps: dict[str, list[float]], sims: dict[tuple[str, int], float], mc: tuple[int, float, int, float]
               ) -> tuple[str, str]:
    """The table of the ``core`` block and the line under it: ``steps`` one control step's times [us] per
    controller, ``sims`` one simulation's wall time [s] per (controller, substeps), ``mc`` (plants, duration [s],
    controllers, wall time [s]) of the Monte Carlo."""
    subs = sorted({sub for _, sub in sims})
    lines = ["| controller | one control step, median / p99 [us] | one 10 s simulation, substeps "
             + " / ".join(str(s) for s in subs) + " [s] |", "|---|---|---|"]
    for name, ts in steps.items():
        t = sorted(ts)
        sim = " / ".join(f"{sims[(name, sub)]:.2f}" if (name, sub) in sims else "-" for sub in subs)
        lines.append(f"| {name} | {statistics.median(t):.2f} / {t[int(0.99 * len(t))]:.2f} | {sim} |")
    plants, duration, controllers, wall = mc
    after = (f"Monte Carlo {plants} x {duration:g} s (+/-15 %), {controllers} controllers: {wall:.1f} s wall."
             if plants else "")
    return "\n".join(lines), after


def bench_step(cfg: Any, name: str) -> list[float]:
    """Times [us] of one control step on the samples it reads in its own simulation (``flexrt sim``'s run of the
    config: the link angle, and the motor angle for a step that measures both), the first 1000 left out."""
    tr = simulate(cfg, name)
    step = build_control_step(cfg, name)
    ys = [float(v) for v in tr["y"]]
    motors = [float(v) for v in tr["q2"]] if step.uses_motor else [None] * len(ys)
    step.reset(ys[0])  # control starts where the arm reads, as in the simulation
    ts = []
    clock = time.perf_counter_ns
    for k, (y, motor) in enumerate(zip(ys, motors, strict=True)):
        t0 = clock()
        step(k, y, motor=motor)
        ts.append((clock() - t0) / 1e3)
    if step.diverged():
        raise SystemExit(f"bench_core: {name} diverged on its own simulation's samples: no step time to give")
    return ts[1000:]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "config" / "default.yaml"))
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--page", type=Path, help="write the timing table into this results page's 'core' block")
    args = ap.parse_args()
    cfg = load_config(args.config)
    start = load_average()
    steps: dict[str, list[float]] = {}
    sims: dict[tuple[str, int], float] = {}
    print("== one control step (observer + controller), pure Python, us")
    for name in cfg.controllers:
        ts = steps[name] = sorted(bench_step(cfg, name))
        print(f"  {name:<12} median {statistics.median(ts):6.2f}  p99 {ts[int(0.99 * len(ts))]:6.2f}")
    print("== one 10 s simulation at 1 kHz, us per sample and total")
    for sub in (cfg.plant.substeps, 20):
        c = dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, substeps=sub))
        for name in c.controllers:
            t0 = time.perf_counter()
            tr = simulate(c, name)
            dt = sims[(name, sub)] = time.perf_counter() - t0
            m = trace_metrics(tr, c.metrics.window)
            print(f"  {name:<12} substeps {sub:>2}: {dt:5.2f} s   RMS e1 {1e3 * m['rms_e1']:.3f} mrad  "
                  f"max e1 {1e3 * m['max_e1']:.3f} mrad  RMS tau {m['rms_tau']:.4f} N m  TV {m['tv_tau']:.2f} N m/s")
    print(f"== Monte Carlo {args.mc} x {cfg.duration:g} s, +/-15 %")
    t0 = time.perf_counter()
    summary, _, _ = run_monte_carlo(cfg, args.mc, 0.15, 1, show_progress=False)
    dt = time.perf_counter() - t0
    for name, s in summary["controllers"].items():
        r = s["rms_e1"]
        print(f"  {name:<12} stable {100 * s['fraction_stable']:.1f} %  RMS e1 p5 {1e3 * r['p5']:.3f} "
              f"p50 {1e3 * r['p50']:.3f} p95 {1e3 * r['p95']:.3f} max {1e3 * r['max']:.3f} mrad")
    print(f"  wall time {dt:.1f} s for {len(summary['controllers'])} controllers")
    table, after = core_table(steps, sims, (args.mc, cfg.duration, len(summary["controllers"]), dt))
    print()
    print(table)
    print(after)
    if args.page is not None:
        text = block(table, command_line("benchmarks/bench_core.py", sys.argv[1:]), machine((start, load_average())),
                     after)
        if not publish(args.page, "core", text, "bench_core"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
