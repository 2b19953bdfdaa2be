"""The whole ``flexrt sim CONFIG --monte-carlo N`` command as a user times it, and where its time goes.

    python benchmarks/bench_sim_mc.py [--config config/default.yaml] [--mc 200] [--repeat 5] [--cold 1] [--phases]
                                      [--flexrt CMD [--flexrt CMD2]] [--page docs/results/performance.md]

Each run is a fresh process (``.venv/bin/flexrt sim ... --out <tmp>``), timed from outside: wall time, and CPU
time (user + sys of the child, all threads). Warm: the numba kernel cache (``~/.cache/flexrt/kernels``) holds
the config's kernels (one unmeasured run first fills it). Cold: a new empty ``FLEXRT_KERNEL_CACHE`` per run, so
every kernel is compiled. Medians and minima over the repeats are printed with the host's load average: on a
shared 2-core machine the wall time follows the other jobs' load (wall >= CPU / 2 at best), the CPU time much
less. ``--phases`` also runs each part once in this process, one after the other on one thread (CPU seconds):
imports, nominal simulations, trace files, plots, and the Monte Carlo batch split into its preparation (sample 0,
trace, tables, kernel load) and its compiled loop. ``--page`` writes the figures (:func:`sim_mc_table`) as the
results page's ``sim-mc`` block (:mod:`results_page`: date, commit, machine and its load, this command).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLEXRT = [str(ROOT / ".venv" / "bin" / "flexrt")]  # this checkout's
sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import block, command_line, load_average, machine, publish  # noqa: E402

TARGET_WALL, TARGET_PLANTS = 5.0, 200  # [s] the target for the whole command with --monte-carlo 200

#: one series: (label, command, wall times [s], CPU times [s])
Series = list[tuple[str, str, list[float], list[float]]]


def _shown(cmd: str) -> str:
    """A flexrt command as the page shows it: relative to this checkout when inside it."""
    try:
        return str(Path(cmd).resolve().relative_to(ROOT))
    except ValueError:
        return cmd


def sim_mc_table(series: Series, phases: list[tuple[str, float, float]]) -> str:
    """The ``sim-mc`` block's tables: per series and command, the runs' wall and CPU time [s] (best, median);
    and, when measured, the parts one after the other on one thread (``phases``: what, CPU [s], wall [s])."""
    lines = ["| kernel cache | command | runs | wall best / median [s] | CPU best / median [s] |",
             "|---|---|---|---|---|"]
    for label, cmd, w, c in series:
        lines.append(f"| {label} | `{_shown(cmd)}` | {len(w)} | {min(w):.2f} / {statistics.median(w):.2f} "
                     f"| {min(c):.2f} / {statistics.median(c):.2f} |")
    if phases:
        lines += ["", "| part (one thread, warm cache) | CPU [s] | wall [s] |", "|---|---|---|"]
        lines += [f"| {what} | {cpu:.2f} | {wall:.2f} |" for what, cpu, wall in phases]
    return "\n".join(lines)


def _load() -> str:
    return "load average " + " ".join(f"{v:.1f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores"


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run_once(cmd: list[str], config: str, mc: int, env: dict[str, str]) -> tuple[float, float, str]:
    out = Path(tempfile.mkdtemp(prefix="bench-sim-mc-"))
    try:
        c0, t0 = _children_cpu(), time.perf_counter()
        p = subprocess.run([*cmd, "sim", config, "--monte-carlo", str(mc), "--out", str(out / "run")],
                           env=env, capture_output=True, text=True, check=False)
        wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
        if p.returncode != 0:
            raise SystemExit(f"flexrt sim failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
        return wall, cpu, p.stdout
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _series(label: str, cmds: list[list[str]], config: str, mc: int, repeat: int, cold: bool,
            into: Series | None = None) -> str:
    """``repeat`` runs of each command, interleaved (A B A B ...) so that each sees the same host load."""
    walls: list[list[float]] = [[] for _ in cmds]
    cpus: list[list[float]] = [[] for _ in cmds]
    stdout = ""
    for _ in range(repeat):
        for i, cmd in enumerate(cmds):
            env = dict(os.environ)
            tmp = None
            if cold:
                tmp = tempfile.mkdtemp(prefix="bench-kernels-")
                env["FLEXRT_KERNEL_CACHE"] = tmp
            try:
                wall, cpu, out = _run_once(cmd, config, mc, env)
            finally:
                if tmp:
                    shutil.rmtree(tmp, ignore_errors=True)
            walls[i].append(wall)
            cpus[i].append(cpu)
            stdout = stdout or out
    print(f"== {label}: {repeat} run(s) each; {_load()} (at the end)")
    for cmd, w, c in zip(cmds, walls, cpus, strict=True):
        if into is not None:
            into.append((label.removesuffix(" kernel cache"), cmd[0], w, c))
        print(f"  {cmd[0]}")
        runs = ", ".join(f"{x:.2f}" for x in w)
        print(f"    wall median {statistics.median(w):.2f} s, min {min(w):.2f} s (runs: {runs})")
        print(f"    CPU  median {statistics.median(c):.2f} s, min {min(c):.2f} s (user + sys, all threads)")
    return stdout


def _phases(config: str, mc: int) -> list[tuple[str, float, float]]:
    """Each part once, one after the other: (what, CPU [s], wall [s])."""
    c = time.process_time()
    t = time.perf_counter()
    laps: list[tuple[str, float, float]] = []

    def lap(what: str) -> None:
        nonlocal c, t
        laps.append((what, time.process_time() - c, time.perf_counter() - t))
        print(f"  {what:<44} CPU {time.process_time() - c:5.2f} s  wall {time.perf_counter() - t:5.2f} s")
        c, t = time.process_time(), time.perf_counter()

    sys.path.insert(0, str(ROOT))
    import numpy as np

    from flexrt.config import load_config
    from flexrt.sim import runfolder
    from flexrt.sim.closed_loop import batch_params, simulate
    from flexrt.sim.compiled import prepare, run_batches
    from flexrt.sim.montecarlo import draw_factors
    lap("import numpy, flexrt.config, flexrt.sim")
    from flexrt.sim import plots
    lap("import plots (matplotlib)")
    cfg = load_config(config)
    traces = [simulate(cfg, name) for name in cfg.controllers]
    lap(f"nominal simulations ({len(traces)}, scalar Python)")
    out = Path(tempfile.mkdtemp(prefix="bench-sim-mc-"))
    try:
        runfolder.prepare(out, cfg)
        runfolder.write_traces(out, traces)
        lap("trace.npz + trace.csv")
        plots.plot_all(traces, out)
        lap("plots of figures 3-6")
        params = batch_params(cfg, draw_factors(mc, 0.15, 1))
        steps = int(round(cfg.duration * cfg.rate_hz))
        batches = [prepare(cfg, name, params, steps) for name in cfg.controllers]
        lap("Monte Carlo: sample 0, trace, tables, kernel load")
        run_batches(batches, threads=1)
        lap(f"Monte Carlo: compiled loop ({mc} x {len(batches)} plants, 1 thread)")
        rms = {name: np.sqrt(np.nanmean(b.e1 ** 2, axis=0)) for name, b in zip(cfg.controllers, batches, strict=True)}
        plots.plot_monte_carlo(rms, out / "monte_carlo.png")
        lap("Monte Carlo histogram")
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return laps


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "config" / "default.yaml"))
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5, help="warm-cache runs")
    ap.add_argument("--cold", type=int, default=1, help="cold-cache runs (each compiles every kernel)")
    ap.add_argument("--phases", action="store_true", help="also the parts, one after the other in this process")
    ap.add_argument("--flexrt", action="append",
                    help="a flexrt command to time (default: this checkout's .venv/bin/flexrt); give it more than once "
                         "to compare checkouts, e.g. another worktree's .venv/bin/flexrt: their runs interleave")
    ap.add_argument("--page", type=Path, help="write the figures into this results page's 'sim-mc' block")
    args = ap.parse_args()
    cmds = [[c] for c in args.flexrt] if args.flexrt else [FLEXRT]
    start = load_average()
    series: Series = []
    print(f"flexrt sim {args.config} --monte-carlo {args.mc}, the whole command in a fresh process")
    if args.cold:
        _series("cold kernel cache", cmds, args.config, args.mc, args.cold, cold=True, into=series)
    for cmd in cmds:
        _run_once(cmd, args.config, args.mc, dict(os.environ))  # fills the cache for the warm runs
    stdout = _series("warm kernel cache", cmds, args.config, args.mc, args.repeat, cold=False, into=series)
    for line in stdout.splitlines():
        if "stable" in line:
            print("  " + line.strip())
    phases: list[tuple[str, float, float]] = []
    if args.phases:
        print(f"== the parts, one after the other on one thread (warm cache); {_load()}")
        phases = _phases(args.config, args.mc)
    if args.page is not None:
        table = sim_mc_table(series, phases)
        after = f"`flexrt sim {_shown(args.config)} --monte-carlo {args.mc}`, each run a fresh process."
        warm = [w for label, _, ws, _ in series if label == "warm" for w in ws]
        if args.mc == TARGET_PLANTS and warm:
            best = min(warm)
            after += (f" Best warm wall time {best:.1f} s against the {TARGET_WALL:g} s target: "
                      f"{'met' if best <= TARGET_WALL else 'not met'}.")
        text = block(table, command_line("benchmarks/bench_sim_mc.py", sys.argv[1:]),
                     machine((start, load_average())), after)
        if not publish(args.page, "sim-mc", text, "bench_sim_mc"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
