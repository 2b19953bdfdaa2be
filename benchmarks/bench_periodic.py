"""Periodic tasks on the embedded hub: how close each frame lands to its grid point, as a listener sees it.

    python benchmarks/bench_periodic.py [--period 0.001] [--seconds 10] [--stock]

Starts the hub (or, with ``--stock``, python-can-remote's own server), runs python-can's ``send_periodic`` from
one client and listens on another. A frame's lateness is its bus stamp (the server's forward time) minus its grid
point. After a stall the server sends once, for the newest grid point passed, so a lateness lies in [0, period)
and a stamp's phase on the grid gives it; the grid's phase is the one that makes the frames least late on
average (the lower edge of the on-time frames' cluster). Grid points without a frame (skipped in stalls) are
counted. Prints p10 / p50 / p90 / p99 / p99.9 / max lateness [us]; compare runs on an idle and a busy host.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402

from flexrt.bus.loopback import LoopbackServer  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--period", type=float, default=0.001, help="[s]")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--stock", action="store_true", help="python-can-remote's own server instead of the hub")
    args = p.parse_args()
    stamps: list[float] = []
    with LoopbackServer(stock=args.stock) as srv:
        tx = can.Bus(interface="remote", channel=srv.url)
        rx = can.Bus(interface="remote", channel=srv.url)
        task = tx.send_periodic(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False), args.period)
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            m = rx.recv(0.5)
            if m is not None and m.arbitration_id == 0x80:
                stamps.append(m.timestamp)
        task.stop()
        tx.shutdown()
        rx.shutdown()
    s, per = np.asarray(stamps), args.period
    phase = np.mod(s - s[0], per)
    candidates = np.unique(np.percentile(phase, np.linspace(0, 100, 401)))
    mean_late = [np.mod(phase - c, per).mean() for c in candidates]
    origin = s[0] + candidates[int(np.argmin(mean_late))]  # the grid phase that makes the frames least late
    late_s = np.mod(s - origin, per)
    late = late_s * 1e6
    k = np.round((s - origin - late_s) / per)
    skipped = int(k[-1] - k[0] + 1 - len(s))
    q = np.percentile(late, [50, 99, 99.9, 10, 90])
    print(f"{'stock server' if args.stock else 'hub'}, period {args.period * 1e3:g} ms, {len(s)} frames, "
          f"{skipped} grid points skipped")
    print(f"lateness us: p10 {q[3]:.0f}  p50 {q[0]:.0f}  p90 {q[4]:.0f}  p99 {q[1]:.0f}  p99.9 {q[2]:.0f}  "
          f"max {late.max():.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
