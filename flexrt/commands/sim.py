"""``flexrt sim CONFIG``: every configured controller on the same true plant, side by side."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from flexrt.config import load_config
from flexrt.errors import ConfigError
from flexrt.sim import plots, runfolder
from flexrt.sim.closed_loop import simulate
from flexrt.sim.metrics import trace_metrics
from flexrt.sim.montecarlo import run_monte_carlo


def register(sub: Any) -> None:
    p = sub.add_parser("sim", help="offline closed-loop simulation of every controller in CONFIG")
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--out", type=Path, help="run folder (default runs/<name>-sim-<time>)")
    p.add_argument("--monte-carlo", type=int, metavar="N", help="also draw N true plants and report robustness")
    p.add_argument("--spread", type=float, default=0.15, help="Monte Carlo: relative spread of I, J, K, MgL")
    p.add_argument("--seed", type=int, default=1, help="Monte Carlo: random seed")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.monte_carlo is not None and args.monte_carlo < 1:
        raise ConfigError(f"--monte-carlo: needs at least 1 plant, got {args.monte_carlo}")
    if not 0.0 <= args.spread < 0.9:
        raise ConfigError(f"--spread: must be in [0, 0.9), got {args.spread}")
    out = runfolder.prepare(args.out or runfolder.default_out_dir(cfg, "sim"), cfg)
    t0 = time.perf_counter()
    traces = [simulate(cfg, name) for name in cfg.controllers]
    metrics: dict[str, Any] = {"config": str(args.config), "window": list(cfg.metrics.window),
                               "controllers": {tr.name: trace_metrics(tr, cfg.metrics.window) for tr in traces}}
    print(f"flexrt sim: {cfg.name}, {len(traces)} controllers, {cfg.duration:g} s at {cfg.rate_hz:g} Hz "
          f"({time.perf_counter() - t0:.1f} s)")
    print(runfolder.comparison_table(metrics["controllers"]))
    runfolder.write_traces(out, traces)
    if args.monte_carlo:
        t1 = time.perf_counter()
        summary, rms, _ = run_monte_carlo(cfg, args.monte_carlo, args.spread, args.seed)
        summary["wall_time_s"] = time.perf_counter() - t1
        metrics["monte_carlo"] = summary
        print(f"monte carlo: {args.monte_carlo} plants, +/-{100 * args.spread:g} %, seed {args.seed} "
              f"({summary['wall_time_s']:.1f} s)")
        for name, s in summary["controllers"].items():
            r = s["rms_e1"]
            pr = " ".join(f"{k} {1e3 * v:.3f}" if v is not None else f"{k} -" for k, v in r.items())
            print(f"  {name:<14} stable {100 * s['fraction_stable']:.1f} %  RMS e1 [mrad]: {pr}")
        if not args.no_plots:
            plots.plot_monte_carlo(rms, out / "monte_carlo.png")
    if not args.no_plots:
        plots.plot_all(traces, out)
    runfolder.write_json(out / "metrics.json", metrics)
    print(f"run folder: {out}")
    return 0
