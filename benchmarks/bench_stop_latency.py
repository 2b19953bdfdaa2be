"""Interruption to torque 0 on the bus: ``flexrt hil`` gets SIGINT (Ctrl-C) or SIGTERM mid-run, and the bus log says
when the first RPDO1 with torque 0 went out.

    PYTHONPATH=. python benchmarks/bench_stop_latency.py [--runs 6] [--signals INT TERM] [--after 2.0]
        [--config config/default.yaml] [--out runs/bench-stop] [--page docs/results/performance.md]

Per run: the delay [ms] from the signal (``time.time()`` just before ``kill``) to the first torque-0 RPDO1 in
``bus.log`` (the hub's receive stamp, same clock), whether torque stayed 0 after it, and the torque the emulated
drive applied last (plant.npz), and how the controller's run ended (a run that ended by itself before the signal
has no delay). Then the median and p90 per signal and over all runs. Another bench on this machine is waited for.
``--page`` writes those (:func:`stop_table`) as the results page's ``stop-latency`` block (:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.results_page import (  # noqa: E402
    block,
    command_line,
    load_average,
    machine,
    publish,
)
from benchmarks.stoplatency import torque_zero_after  # noqa: E402
from flexrt.config import load_config  # noqa: E402

#: one run: (signal name, delay [s] or None, torque held at 0, last applied torque [N m] or None, how it ended)
Run = tuple[str, float | None, bool, float | None, str]


def stop_table(runs: list[Run]) -> str:
    """The ``stop-latency`` block's table: per signal and over all, the runs, how many reached torque 0 and held it,
    and the delay's median, p90 and max [ms] over the runs that have one."""
    lines = ["| signal | runs | torque 0 sent and held | signal to torque 0: median / p90 / max [ms] |",
             "|---|---|---|---|"]
    names = list(dict.fromkeys(r[0] for r in runs))
    for name in [*names, "all"] if len(names) > 1 else names:
        mine = [r for r in runs if name in ("all", r[0])]
        d = [r[1] for r in mine if r[1] is not None]
        held = sum(1 for r in mine if r[1] is not None and r[2])
        fig = (f"{np.median(d) * 1e3:.2f} / {np.percentile(d, 90) * 1e3:.2f} / {max(d) * 1e3:.2f}" if d else
               "- (no run reached torque 0 after the signal)")
        label = "all" if name == "all" else f"SIG{name}"
        lines.append(f"| {label} | {len(mine)} | {held} of {len(mine)} | {fig} |")
    ended = sorted({r[4] for r in runs if r[1] is None and r[4]})
    if ended:
        lines.append("")
        lines.append(f"Runs without a delay ended by themselves: {'; '.join(ended)}.")
    return "\n".join(lines)


def one_run(config: Path, out: Path, sig: signal.Signals, after: float
            ) -> tuple[float | None, bool, float | None, str]:
    """(delay [s] or None, torque held at 0, last applied torque [N m] or None, how the controller's run ended) of
    one interrupted bench."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    while True:  # another bench on this machine (the lock refuses ours): wait for it
        proc = subprocess.Popen([sys.executable, "-m", "flexrt", "hil", str(config), "--duration", "20", "--out",
                                 str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        assert proc.stdout is not None
        said = []
        for line in proc.stdout:
            said.append(line)
            if "controller started" in line:
                break
        if any("controller started" in line for line in said):
            break
        proc.wait(30)
        if not any("another bench is running" in line for line in said):
            raise SystemExit("".join(said))
        time.sleep(1.0)
    time.sleep(after)  # bring-up, then control
    t_signal = time.time()
    proc.send_signal(sig)
    proc.communicate(timeout=120)
    node = load_config(config).drive.node_id
    zero = torque_zero_after(out / "bus.log", node, t_signal) if (out / "bus.log").exists() else None
    last = None
    if (out / "plant.npz").exists():
        with np.load(out / "plant.npz") as p:
            last = float(p["tau"][-1])
    end = json.loads((out / "timing.json").read_text()).get("end", "") if (out / "timing.json").exists() else ""
    return (zero.delay if zero else None), bool(zero and zero.held), last, str(end)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--signals", nargs="+", default=["INT", "TERM"], choices=["INT", "TERM", "HUP"])
    ap.add_argument("--after", type=float, default=2.0, help="seconds after 'controller started' [s]")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-stop")
    ap.add_argument("--page", type=Path, help="write the figures into this results page's 'stop-latency' block")
    args = ap.parse_args()
    start = load_average()
    delays: dict[str, list[float]] = {s: [] for s in args.signals}
    runs: list[Run] = []
    print(f"{'run':>4} {'signal':>7} {'to torque 0 [ms]':>17} {'held at 0':>10} {'last applied [N m]':>19}  end")
    for i in range(args.runs):
        name = args.signals[i % len(args.signals)]
        d, held, last, end = one_run(args.config, args.out / f"run{i}", getattr(signal, f"SIG{name}"), args.after)
        runs.append((name, d, held, last, end))
        if d is not None:
            delays[name].append(d)
        print(f"{i:>4} {'SIG' + name:>7} {'-' if d is None else f'{d * 1e3:.2f}':>17} {str(held):>10} "
              f"{'-' if last is None else f'{last:+.4f}':>19}  {end}", flush=True)
    every = [d for v in delays.values() for d in v]
    for name, v in [*delays.items(), ("all", every)]:
        if v:
            print(f"SIG{name if name != 'all' else '*'}: {len(v)} runs, median {np.median(v) * 1e3:.2f} ms, "
                  f"p90 {np.percentile(v, 90) * 1e3:.2f} ms, max {max(v) * 1e3:.2f} ms")
    if args.page is not None:
        text = block(stop_table(runs), command_line("benchmarks/bench_stop_latency.py", sys.argv[1:]),
                     machine((start, load_average())),
                     "Signal: `time.time()` just before `kill`; torque 0: the hub's receive stamp of the first RPDO1 "
                     "with torque 0 in `bus.log` (the same clock); SIGINT and SIGTERM alternate.")
        if not publish(args.page, "stop-latency", text, "bench_stop_latency"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
