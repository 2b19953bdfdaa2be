"""Master cycle figures: one control cycle (begin, read, update, write) on an in-memory bus.

    python benchmarks/bench_cycle.py [--cycles 20000] [--layout compact standard] [--page docs/results/performance.md]

The bus echoes the loop's own frames (as ``receive_own_messages`` does: the sample starts at the SYNC's echo),
answers every SYNC at once with the layout's TPDOs from prebuilt, reused frames, reports as torque actual the
torque of the last RPDO1 (as the drive does, so the plausibility watchdog holds), and keeps the drive's CiA 402
state with the emulator's pure state machine, so the figures are the loop's own work (plus the control
step: the shipped ``design_a``, and a zero law for the loop alone). Also printed: the Python heap's growth over the
measured cycles (tracemalloc), which must stay at zero for a hot path that allocates nothing lasting.
``--page`` writes the figures (:func:`cycle_table`) as the results page's ``cycle`` block (:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import array
import dataclasses
import math
import statistics
import sys
import time
import tracemalloc
from collections import deque
from pathlib import Path
from typing import Any

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from emulator.statemachine import StateMachine  # noqa: E402
from flexrt.config import load_config  # noqa: E402
from flexrt.control.runtime import build_control_step  # noqa: E402
from flexrt.master import pdomap  # noqa: E402
from flexrt.master.cycle.loop import ControlLoop, Phase  # noqa: E402
from flexrt.model.build import drive_scaling  # noqa: E402
from flexrt.protocol import cia301, codec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import block, command_line, load_average, machine, publish  # noqa: E402


def cycle_table(rows: list[tuple[str, str, list[float], int]]) -> str:
    """The ``cycle`` block's table: per (layout, law, sorted cycle times [us], heap growth [B]) the median, p99 and
    max of one cycle and the heap's growth over as many more cycles."""
    lines = ["| PDO layout | law | cycle median [us] | p99 [us] | max [us] | heap growth over as many more cycles |",
             "|---|---|---|---|---|---|"]
    for layout, law, ts, growth in rows:
        lines.append(f"| {layout} | {law} | {statistics.median(ts):.2f} | {ts[int(0.99 * len(ts))]:.2f} "
                     f"| {ts[-1]:.2f} | {growth} B over {len(ts)} |")
    return "\n".join(lines)


class CannedDrive(can.BusABC):
    """An in-memory bus with a drive behind it: on SYNC it queues the sample's TPDOs (prebuilt, reused)."""

    def __init__(self, layout: str, node_id: int = 1, link_counts_per_rev: int = 2**17) -> None:
        super().__init__(channel="canned")
        self.sm = StateMachine()
        self.cw = 0
        self.rpdo_id = cia301.RPDO1_BASE + node_id
        self.k = 0
        self.scale = link_counts_per_rev / (2 * math.pi)
        self.layout = layout
        self.frames = [can.Message(arbitration_id=p.cob_id, data=bytearray(p.layout.size), is_extended_id=False)
                       for p in pdomap.sample_pdos(node_id, layout)]
        self.queue: deque[can.Message] = deque()
        self.echoes = {i: can.Message(arbitration_id=i, data=bytearray(8), is_extended_id=False, is_rx=False)
                       for i in (cia301.SYNC_ID, self.rpdo_id, cia301.NMT_ID)}  # reused: no allocation per frame
        self.pending_torque = self.torque = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        aid = msg.arbitration_id
        echo = self.echoes.get(aid)
        if echo is not None:
            echo.data[: len(msg.data)] = msg.data
            echo.dlc = len(msg.data)
            echo.timestamp = time.time()
            self.queue.append(echo)
        if aid == self.rpdo_id:
            self.cw, self.pending_torque = codec.RPDO1.unpack_from(msg.data)
        elif aid == cia301.SYNC_ID:
            self.sm.controlword(self.cw)
            self.torque = self.pending_torque  # applied at SYNC, reported in this SYNC's sample
            sw = self.sm.statusword()
            link = int(0.5 * math.sin(self.k * 1e-3) * self.scale)
            self.k += 1
            now = time.time()
            if self.layout == "compact":
                codec.TPDO_COMPACT.pack_into(self.frames[0].data, 0, sw, link, self.torque)
            else:
                codec.TPDO1.pack_into(self.frames[0].data, 0, sw, self.torque, 10)
                codec.TPDO2.pack_into(self.frames[1].data, 0, link, 0)
                codec.TPDO3.pack_into(self.frames[2].data, 0, link)
            for m in self.frames:
                m.timestamp = now
                self.queue.append(m)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.popleft() if self.queue else None), True

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.queue.popleft() if self.queue else None


class ZeroStep:
    """The loop alone: a law that commands nothing."""

    xhat = (0.0, 0.0, 0.0, 0.0)
    dhat = 0.0
    uses_motor = False
    REFERENCE = (0.0, 0.0, 0.0, 0.0, 0.0)

    def reset(self, y0: float | None = None) -> None:
        pass

    def __call__(self, k: int, y: float | None, motor: float | None = None) -> float:
        return 0.0

    def reference_at(self, k: int) -> tuple[float, ...]:
        return self.REFERENCE

    def coast(self, k: int) -> None:
        pass

    def diverged(self) -> bool:
        return False

    def predicted_link(self) -> float:
        return math.nan


def bench(cfg: Any, step: Any, layout: str, cycles: int) -> tuple[list[float], int]:
    """Per-cycle times [us] over ``cycles`` control cycles, then the heap growth [B] over as many more."""
    cfg = dataclasses.replace(cfg, drive=dataclasses.replace(cfg.drive, pdo_layout=layout),
                              supervision=dataclasses.replace(cfg.supervision, max_following_error=None))
    bus = CannedDrive(layout)
    loop = ControlLoop(cfg, bus, step, drive_scaling(cfg), duration=(2 * cycles + 2000) * cfg.period,
                       heartbeat_timeout=None)
    clock, monotonic, window = time.perf_counter_ns, time.monotonic, loop.cycle.window
    cy = loop.cycle
    times = array.array("d", bytes(8 * cycles))  # preallocated: the benchmark itself allocates nothing per cycle

    def cycle() -> None:
        now = monotonic()
        cy.begin(1, now, now)
        cy.write(cy.read(now + window) or cy.update())  # update only without a stop from read, as the loop runs

    for _ in range(1000):  # enabling handshake and warm-up
        cycle()
    assert loop.phase is Phase.CONTROL
    assert cy.inbox.echo and loop.missed == 0 and cy.guards.torque.mismatches == 0  # the real path: bus order
    for n in range(cycles):
        t0 = clock()
        cycle()
        times[n] = (clock() - t0) / 1e3
    tracemalloc.start()
    heap0 = tracemalloc.get_traced_memory()[0]
    for _ in range(cycles):
        cycle()
    growth = tracemalloc.get_traced_memory()[0] - heap0
    tracemalloc.stop()
    bus.shutdown()
    return sorted(times), growth


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "config" / "default.yaml"))
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--layout", nargs="+", default=["compact", "standard"])
    ap.add_argument("--page", type=Path, help="write the figures into this results page's 'cycle' block")
    args = ap.parse_args()
    cfg = load_config(args.config)
    start = load_average()
    rows: list[tuple[str, str, list[float], int]] = []
    print("== one control cycle (begin_cycle + send_sync + collect + command), in-memory bus, us")
    for layout in args.layout:
        for name, step in (("zero law", ZeroStep()), ("design_a", build_control_step(cfg, "design_a"))):
            ts, growth = bench(cfg, step, layout, args.cycles)
            rows.append((layout, name, ts, growth))
            print(f"  {layout:<8} {name:<9} median {statistics.median(ts):6.2f}  p99 {ts[int(0.99 * len(ts))]:6.2f}"
                  f"  max {ts[-1]:7.2f}   heap growth over {len(ts)} more cycles: {growth} B")
    if args.page is not None:
        text = block(cycle_table(rows), command_line("benchmarks/bench_cycle.py", sys.argv[1:]),
                     machine((start, load_average())),
                     "One control cycle: begin, read, update, write, on the in-memory drive; the zero law is the loop "
                     "alone, design_a the loop with the shipped control step.")
        if not publish(args.page, "cycle", text, "bench_cycle"):
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
