"""Control-core figures: one control step, one 10 s simulation, Monte Carlo 200 x 10 s.

    python benchmarks/bench_core.py [--mc 200]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexrt.config import load_config  # noqa: E402
from flexrt.control.runtime import build_control_step  # noqa: E402
from flexrt.sim.closed_loop import simulate  # noqa: E402
from flexrt.sim.metrics import trace_metrics  # noqa: E402
from flexrt.sim.montecarlo import run_monte_carlo  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def bench_step(cfg, name: str, n: int = 20000) -> list[float]:
    step = build_control_step(cfg, name)
    ts = []
    y = 0.0
    clock = time.perf_counter_ns
    for k in range(n):
        y = 0.3 * ((k % 1000) / 1000.0)
        t0 = clock()
        step(k, y)
        ts.append((clock() - t0) / 1e3)
    return ts[1000:]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "config" / "default.yaml"))
    ap.add_argument("--mc", type=int, default=200)
    args = ap.parse_args()
    cfg = load_config(args.config)
    print("== one control step (observer + controller), pure Python, us")
    for name in cfg.controllers:
        ts = sorted(bench_step(cfg, name))
        print(f"  {name:<12} median {statistics.median(ts):6.2f}  p99 {ts[int(0.99 * len(ts))]:6.2f}")
    print("== one 10 s simulation at 1 kHz, us per sample and total")
    for sub in (cfg.plant.substeps, 20):
        c = dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, substeps=sub))
        for name in c.controllers:
            t0 = time.perf_counter()
            tr = simulate(c, name)
            dt = time.perf_counter() - t0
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
