"""SYNC -> sample latency as the bus saw it: from a run folder's bus.log (candump -L, stamped by the bus).

    python benchmarks/hop_latency.py RUN_DIR [--node 1]

For every SYNC, the time until the last TPDO of the drive's sample (the highest TPDO COB-ID seen after that
SYNC and before the next one) and until the controller's RPDO1; p50 / p99 / p99.9 [us]. On the loopback hub the
stamps are the hub's receive times; on socketcan they are the kernel's.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

LINE = re.compile(r"^\((\d+\.\d+)\) \S+ ([0-9A-F]{3})#")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path)
    p.add_argument("--node", type=int, default=1)
    args = p.parse_args()
    tpdos = {0x180 + args.node, 0x280 + args.node, 0x380 + args.node}
    rpdo = 0x200 + args.node
    sync_t: float | None = None
    last_tpdo: float | None = None
    rpdo_t: float | None = None
    to_sample: list[float] = []
    to_rpdo: list[float] = []

    def close_cycle() -> None:
        if sync_t is not None and last_tpdo is not None:
            to_sample.append(last_tpdo - sync_t)
            if rpdo_t is not None:
                to_rpdo.append(rpdo_t - sync_t)

    for line in (args.run / "bus.log").read_text().splitlines():
        m = LINE.match(line)
        if not m:
            continue
        t, cob = float(m.group(1)), int(m.group(2), 16)
        if cob == 0x080:
            close_cycle()
            sync_t, last_tpdo, rpdo_t = t, None, None
        elif sync_t is not None and cob in tpdos and rpdo_t is None:
            last_tpdo = t
        elif sync_t is not None and cob == rpdo and last_tpdo is not None and rpdo_t is None:
            rpdo_t = t
    if not to_sample:
        print("no SYNC -> TPDO pairs in the bus log", file=sys.stderr)
        return 1
    for name, v in (("SYNC -> last TPDO", to_sample), ("SYNC -> RPDO1", to_rpdo)):
        a = np.array(v) * 1e6
        q = np.percentile(a, [50, 99, 99.9])
        print(f"{name:18s} {a.size:6d} cycles  p50 {q[0]:7.1f}  p99 {q[1]:7.1f}  p99.9 {q[2]:7.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
