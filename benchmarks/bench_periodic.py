"""Periodic tasks on the embedded hub: how close each frame lands to its grid point, as a listener sees it.

    python benchmarks/bench_periodic.py [--period 0.001 ...] [--seconds 10] [--stock | --server hub stock]
                                        [--page docs/results/performance.md]

Starts the hub (or, with ``--stock``, python-can-remote's own server), runs python-can's ``send_periodic`` from
one client and listens on another. A frame's lateness is its bus stamp (the server's forward time) minus its grid
point. After a stall the server sends once, for the newest grid point passed, so a lateness lies in [0, period)
and a stamp's phase on the grid gives it; the grid's phase is the one that makes the frames least late on
average (the lower edge of the on-time frames' cluster). Grid points without a frame (skipped in stalls) are
counted. Prints p10 / p50 / p90 / p99 / p99.9 / max lateness [us]; compare runs on an idle and a busy host.
With several periods or servers, one run each (server by server, period by period). ``--page`` writes a line per
run (:func:`periodic_table`) as the results page's ``periodic`` block (:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402

from flexrt.bus.loopback import LoopbackServer  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_page import block, command_line, load_average, machine, publish  # noqa: E402


@dataclass(frozen=True)
class Lateness:
    """One run: the frames' lateness against the grid [us] and the grid points without a frame."""

    server: str  # "hub" or "stock server"
    period: float  # [s]
    seconds: float
    late_us: np.ndarray
    skipped: int

    def percentiles(self) -> dict[str, float]:
        q = np.percentile(self.late_us, [10, 50, 90, 99, 99.9])
        return {"p10": q[0], "p50": q[1], "p90": q[2], "p99": q[3], "p99.9": q[4], "max": float(self.late_us.max())}


def lateness(stamps: list[float], period: float) -> tuple[np.ndarray, int]:
    """Each frame's lateness [us] against the grid, and the grid points skipped (see the module's doc)."""
    s, per = np.asarray(stamps), period
    phase = np.mod(s - s[0], per)
    candidates = np.unique(np.percentile(phase, np.linspace(0, 100, 401)))
    mean_late = [np.mod(phase - c, per).mean() for c in candidates]
    origin = s[0] + candidates[int(np.argmin(mean_late))]  # the grid phase that makes the frames least late
    late_s = np.mod(s - origin, per)
    late = late_s * 1e6
    k = np.round((s - origin - late_s) / per)
    return late, int(k[-1] - k[0] + 1 - len(s))


def _us(v: float) -> str:
    """A lateness as the page shows it: us below 1 ms, else ms."""
    return f"{v:.0f} us" if v < 1000 else f"{v / 1000:.2g} ms"


def periodic_table(runs: list[Lateness]) -> str:
    """The ``periodic`` block's table: a line per run."""
    lines = ["| server | period | run | frames | grid points skipped | lateness p10 / p50 / p90 / p99 / p99.9 | max |",
             "|---|---|---|---|---|---|---|"]
    for r in runs:
        q = r.percentiles()
        points = len(r.late_us) + r.skipped
        share = 100 * r.skipped / points if points else 0.0
        lines.append(f"| {r.server} | {r.period * 1e3:g} ms | {r.seconds:g} s | {len(r.late_us)} | {r.skipped} "
                     f"({share:.2g} %) | {' / '.join(_us(q[k]) for k in ('p10', 'p50', 'p90', 'p99', 'p99.9'))} "
                     f"| {_us(q['max'])} |")
    return "\n".join(lines)


def measure(stock: bool, period: float, seconds: float) -> Lateness:
    """One run of ``seconds`` on the hub (or the stock server)."""
    stamps: list[float] = []
    with LoopbackServer(stock=stock) as srv:
        tx = can.Bus(interface="remote", channel=srv.url)
        rx = can.Bus(interface="remote", channel=srv.url)
        task = tx.send_periodic(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False), period)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = rx.recv(0.5)
            if m is not None and m.arbitration_id == 0x80:
                stamps.append(m.timestamp)
        task.stop()
        tx.shutdown()
        rx.shutdown()
    late, skipped = lateness(stamps, period)
    return Lateness("stock server" if stock else "hub", period, seconds, late, skipped)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--period", type=float, nargs="+", default=[0.001], help="[s]; several: one run each")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--stock", action="store_true", help="python-can-remote's own server instead of the hub")
    p.add_argument("--server", nargs="+", choices=["hub", "stock"], help="the servers to run (default: hub)")
    p.add_argument("--page", type=Path, help="write a line per run into this results page's 'periodic' block")
    args = p.parse_args()
    servers = args.server or (["stock"] if args.stock else ["hub"])
    start = load_average()
    runs = []
    for server in servers:
        for period in args.period:
            r = measure(server == "stock", period, args.seconds)
            runs.append(r)
            q = r.percentiles()
            print(f"{r.server}, period {period * 1e3:g} ms, {len(r.late_us)} frames, {r.skipped} grid points skipped")
            print(f"lateness us: p10 {q['p10']:.0f}  p50 {q['p50']:.0f}  p90 {q['p90']:.0f}  p99 {q['p99']:.0f}  "
                  f"p99.9 {q['p99.9']:.0f}  max {q['max']:.0f}", flush=True)
    if args.page is not None:
        text = block(periodic_table(runs), command_line("benchmarks/bench_periodic.py", sys.argv[1:]),
                     machine((start, load_average())))
        if not publish(args.page, "periodic", text, "bench_periodic"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
