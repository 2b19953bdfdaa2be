"""Tuning-trial figures: one trial (true plant + 16 corners, 10 s each), Monte Carlo 200, per-step cost, check.

    python benchmarks/bench_trial.py [--config config/default.yaml] [--controller design_a] [--mc 200] [--repeat 3]
                                     [--page docs/results/performance.md]

A trial is :func:`flexrt.sim.trial.run_trial` (the compiled batch of 17 plants at the config's rate and CAN
timing). The first call in a process pays for loading (or, for a new structure, compiling) the kernel; that
figure is printed apart, and the trial time is the median of ``--repeat`` warm runs. The per-step cost is CPU
time per plant and sample on one thread. The host's load average is printed with the figures: on a shared
machine the wall times follow it. ``--page`` writes the timing figures (:func:`trial_table`) as the results page's
``trial`` block (:mod:`results_page`: date, commit, machine and its load, this command).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexrt.config import load_config  # noqa: E402
from flexrt.sim import compiled  # noqa: E402
from flexrt.sim.closed_loop import batch_params, simulate_batch  # noqa: E402
from flexrt.sim.compiled import default_threads  # noqa: E402
from flexrt.sim.montecarlo import draw_factors, run_monte_carlo  # noqa: E402
from flexrt.sim.stability import check_controller  # noqa: E402
from flexrt.sim.trial import run_trial  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import block, command_line, load_average, machine, publish  # noqa: E402


def _spread(values: list[float], digits: int) -> str:
    """median (lo-hi) of ``values``; one value alone."""
    med = f"{statistics.median(values):.{digits}f}"
    if len(values) < 2:
        return med
    return f"{med} ({min(values):.{digits}f}-{max(values):.{digits}f})"


def trial_table(f: dict[str, Any]) -> str:
    """The table of the ``trial`` block from the figures :func:`main` collects: ``controller``, ``plants``,
    ``duration`` [s], ``threads``, ``first_call`` [s], ``trial_wall`` and ``trial_cpu`` (lists, [s]), ``check``
    ({compiled: (wall, cpu)} [s]), ``step_us`` (CPU per plant and sample), and with a Monte Carlo ``mc`` (plants,
    controllers, wall [s], CPU [s])."""
    name = f["controller"]
    lines = ["| what | wall [s] | CPU [s] |", "|---|---|---|",
             f"| first call in a process (kernel load, or compile for a new structure) | {f['first_call']:.2f} | |",
             f"| one trial of {name} ({f['plants']} plants x {f['duration']:g} s, {f['threads']} threads), median "
             f"(range) of {len(f['trial_wall'])} | {_spread(f['trial_wall'], 3)} | {_spread(f['trial_cpu'], 3)} |"]
    for compiled_, (wall, cpu) in sorted(f["check"].items()):
        lines.append(f"| `flexrt check`'s check of {name} ({f['plants']} plants), "
                     f"{'compiled' if compiled_ else 'pure Python'} | {wall:.3f} | {cpu:.3f} |")
    if f.get("mc"):
        plants, controllers, wall, cpu = f["mc"]
        lines.append(f"| Monte Carlo {plants} x {f['duration']:g} s x {controllers} controllers (the simulation of "
                     f"`flexrt sim --monte-carlo {plants}`) | {wall:.2f} | {cpu:.2f} |")
    lines.append(f"| compiled loop, one thread, per plant and sample | | {f['step_us']:.2f} us |")
    return "\n".join(lines)


def _load() -> str:
    return "load average " + " ".join(f"{v:.1f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores"


def _kernel_cpu(cfg: Any, name: str, plants: int, steps: int) -> float:
    """CPU seconds of the compiled loop alone (samples 1..steps-1 of ``plants`` plants, one thread)."""
    params = batch_params(cfg, draw_factors(plants, 0.15, 1))
    z1, _ = compiled.first_period(cfg, name, params)
    kernel = compiled.build(cfg, name, steps)
    tab = kernel.program.table_values(steps, compiled._TABLE_CACHE)
    c = np.array(kernel.program.consts, dtype=float)
    fn = compiled.runner(kernel.source)
    e1, uu, div_k = np.full((steps, plants), np.nan), np.full((steps, plants), np.nan), np.full(plants, -1)
    c0 = time.process_time()
    fn(params, z1, kernel.vidx, tab, c, e1, uu, div_k, 0, plants)
    return time.process_time() - c0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "config" / "default.yaml"))
    ap.add_argument("--controller", default="design_a")
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--page", type=Path, help="write the timing table into this results page's 'trial' block")
    args = ap.parse_args()
    cfg = load_config(args.config)
    name = args.controller
    start = load_average()
    fig: dict[str, Any] = {"controller": name, "duration": cfg.duration, "threads": default_threads(), "check": {}}
    steps = int(round(cfg.duration * cfg.rate_hz))
    print(f"== {cfg.name}: {name}, {cfg.duration:g} s at {cfg.rate_hz:g} Hz, delay {cfg.sensing.delay_periods}, "
          f"quantised link {cfg.sensing.quantise_link}, torque {cfg.sensing.quantise_torque}; {_load()}")

    t0 = time.perf_counter()
    simulate_batch(cfg, name, draw_factors(1, 0.0, 0), duration=2 / cfg.rate_hz)
    fig["first_call"] = time.perf_counter() - t0
    print(f"  kernel load or compile (first call in this process): {fig['first_call']:.2f} s")

    walls, cpus, res = [], [], None
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_trial(cfg, name)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    assert res is not None
    fig.update(plants=len(res.factors), trial_wall=walls, trial_cpu=cpus)
    print(f"== one trial (true plant + 16 corners of +/-15 %, {len(res.factors)} x {cfg.duration:g} s, "
          f"{default_threads()} threads)")
    print(f"  wall median {statistics.median(walls):.3f} s  (runs: {', '.join(f'{w:.3f}' for w in walls)}); "
          f"CPU median {statistics.median(cpus):.3f} s (all threads)")
    print(f"  true plant   RMS e1 {1e3 * res.rms_e1[0]:.3f} mrad  TV {res.tv[0]:.3f} N m/s  "
          f"diverged {bool(res.diverged[0])}")
    worst_e = int(max(range(1, 17), key=lambda i: res.rms_e1[i]))
    worst_t = int(max(range(1, 17), key=lambda i: res.tv[i]))
    print(f"  worst corner RMS e1 {1e3 * res.rms_e1[worst_e]:.3f} mrad at {res.factors[worst_e].tolist()}")
    print(f"  worst corner TV {res.tv[worst_t]:.3f} N m/s at {res.factors[worst_t].tolist()}")
    print(f"  stable on all 17: {res.all_stable}")

    check_controller(cfg, name, compiled=True)  # load (or compile) its kernel
    for use_compiled in (False, True):
        t0, c0 = time.perf_counter(), time.process_time()
        check_controller(cfg, name, compiled=use_compiled)
        fig["check"][use_compiled] = (time.perf_counter() - t0, time.process_time() - c0)
        print(f"== check_controller({name}, compiled={use_compiled}) (17 plants, numerical linearisation): "
              f"wall {time.perf_counter() - t0:.3f} s, CPU {time.process_time() - c0:.3f} s")

    cpu = _kernel_cpu(cfg, name, 8, steps)
    fig["step_us"] = 1e6 * cpu / (8 * (steps - 1))
    print(f"== per step, one thread: {1e6 * cpu / (8 * (steps - 1)):.2f} us CPU per plant and sample in the compiled "
          f"loop (plant RK4 x {cfg.plant.substeps} + control step + checks)")

    if args.mc:
        t0, c0 = time.perf_counter(), time.process_time()
        summary, _, _ = run_monte_carlo(cfg, args.mc, 0.15, 1, show_progress=False)
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        fig["mc"] = (args.mc, len(cfg.controllers), dt, cpu)
        print(f"== Monte Carlo {args.mc} x {cfg.duration:g} s x {len(cfg.controllers)} controllers "
              f"(flexrt sim --monte-carlo {args.mc}'s simulation)")
        print(f"  wall {dt:.2f} s  ({args.mc * len(cfg.controllers) * steps / dt / 1e6:.2f} M plant-samples/s), "
              f"CPU {cpu:.2f} s (all threads); {_load()}")
        for cname, s in summary["controllers"].items():
            print(f"  {cname:<12} stable {100 * s['fraction_stable']:.1f} %  RMS e1 p50 {1e3 * s['rms_e1']['p50']:.3f} "
                  f"max {1e3 * s['rms_e1']['max']:.3f} mrad")
    table = trial_table(fig)
    print()
    print(table)
    if args.page is not None:
        text = block(table, command_line("benchmarks/bench_trial.py", sys.argv[1:]), machine((start, load_average())))
        if not publish(args.page, "trial", text, "bench_trial"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
