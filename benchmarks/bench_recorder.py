"""Flight recorder figures: the cost of one flush, and the control cycle with and without the records streamed.

    python benchmarks/bench_recorder.py [--cycles 20000] [--dir runs/bench-recorder]
                                        [--page docs/results/performance.md]

1. One flush of :class:`~flexrt.master.records.CycleRecords` (the rows of 50 cycles, ``FLUSH_INTERVAL`` at 1 kHz:
   one ``os.write`` of a slice of the preallocated rows) and of the emulator's :class:`~emulator.record.Recorder`
   (50 SYNC rows), into a stream file in ``--dir`` (the disk the run folders are on).
2. One control cycle as :meth:`ControlLoop.run` runs it (begin_cycle, send_sync, collect, command, then the
   recorder's ``stream(now)``) on bench_cycle.py's in-memory drive, design_a law, compact layout: streaming on and
   off, alternated in blocks in one process; the Python heap's growth over as many more cycles, streaming off and on.

``--page`` writes the figures (:func:`recorder_table`) as the results page's ``recorder`` block (:mod:`results_page`).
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
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_cycle import CannedDrive  # noqa: E402
from results_page import block, command_line, load_average, machine, publish  # noqa: E402

from emulator.record import Recorder  # noqa: E402
from flexrt.config import load_config  # noqa: E402
from flexrt.control.runtime import build_control_step  # noqa: E402
from flexrt.master.cycle.loop import ControlLoop, Phase  # noqa: E402
from flexrt.master.records import FLUSH_INTERVAL, ROW, CycleRecords  # noqa: E402
from flexrt.model.build import drive_scaling  # noqa: E402
from flexrt.recording import plant  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def stats(us: list[float]) -> str:
    s = sorted(us)
    return f"median {statistics.median(s):7.2f}  p99 {s[int(0.99 * len(s))]:7.2f}  max {s[-1]:8.2f} us"


def _cells(us: list[float]) -> str:
    s = sorted(us)
    return f"{statistics.median(s):.2f} | {s[int(0.99 * len(s))]:.2f} | {s[-1]:.2f}"


def recorder_table(flush: dict[str, tuple[int, list[float]]], cycles: dict[bool, list[float]],
                   growth: dict[bool, int], grown_over: int) -> str:
    """The ``recorder`` block's table: one flush per recorder (``flush``: what -> (bytes a flush, times [us])), one
    cycle with streaming off and on (times [us]), and the heap's growth [B] over ``grown_over`` more cycles."""
    lines = ["| what | median [us] | p99 [us] | max [us] | heap growth |", "|---|---|---|---|---|"]
    for what, (size, ts) in flush.items():
        lines.append(f"| one flush of the {what} ({size / 1000:.3g} kB) | {_cells(ts)} | |")
    for on in (False, True):
        if on in cycles:
            lines.append(f"| one cycle as `run` runs it, streaming {'on' if on else 'off'} | {_cells(cycles[on])} "
                         f"| {growth[on]} B over {grown_over} cycles |")
    return "\n".join(lines)


def flush_costs(folder: Path, flushes: int, rows: int) -> tuple[list[float], list[float]]:
    """Per-flush times [us] of the controller's records and of the emulator's recorder, ``rows`` rows each."""
    rec = CycleRecords(flushes * rows + 1, 0.001)
    rec.stream_to(folder / "records.stream", {})
    rec.flush(0.0)
    ctl = []
    for f in range(flushes):
        for r in range(rows):
            i = rec.open_row(f * rows + r, f * rows + r, 1.0)
            rec.finish_row(i, 0x0F, 0, 0.1)
        t0 = time.perf_counter_ns()
        rec.flush(float(f))
        ctl.append((time.perf_counter_ns() - t0) / 1e3)
    rec.close_stream()
    emu = Recorder(chunk=4096)
    emu.stream_to(folder / "plant.stream", {})
    emu.flush(0.0)
    drive = []
    for f in range(flushes):
        for _ in range(rows):  # rows as the drive writes them (no node needed to time the write)
            if emu._row >= emu.chunk:
                emu._grow()
            emu._chunks[-1][emu._row]["kind"] = plant.KIND_SYNC
            emu._row += 1
            emu.rows += 1
        t0 = time.perf_counter_ns()
        emu.flush(float(f))
        drive.append((time.perf_counter_ns() - t0) / 1e3)
    emu.close_stream()
    return ctl, drive


def cycle_times(cfg: Any, folder: Path, cycles: int, block: int = 1000) -> tuple[list[float], list[float], dict]:
    """Per-cycle times [us] with streaming off / on (alternating blocks of ``block`` cycles), then the heap growth
    [B] over ``cycles`` more with it off and on (the second of two runs each: the first has first-time costs).
    The recorder sees 1 kHz time (a flush every 50 cycles, as on the bench), whatever the speed the cycles run at."""
    # the canned drive answers a fixed torque actual and no real plant: those watchdogs off
    cfg = dataclasses.replace(cfg, supervision=dataclasses.replace(cfg.supervision, max_following_error=None,
                                                                   torque_actual_band=1e9))
    bus = CannedDrive("compact")
    loop = ControlLoop(cfg, bus, build_control_step(cfg, "design_a"), drive_scaling(cfg),
                       duration=(3 * cycles + 3000) * cfg.period, heartbeat_timeout=None)
    rec = loop.records
    clock, monotonic, window, period = time.perf_counter_ns, time.monotonic, loop.cycle.window, cfg.period
    cy = loop.cycle
    times = {False: array.array("d", bytes(8 * cycles)), True: array.array("d", bytes(8 * cycles))}
    k = 0

    def cycle() -> None:
        nonlocal k
        now = monotonic()
        cy.begin(1, now, now)
        cy.write(cy.read(now + window) or cy.update())  # update only without a stop from read, as the loop runs
        cy.outbox.heartbeat(monotonic())
        monotonic()  # ControlLoop.run reads its clock for the hook
        rec.stream(k * period)
        k += 1

    for _ in range(1000):  # enabling handshake and warm-up
        cycle()
    assert loop.phase is Phase.CONTROL
    rec.stream_to(folder / "loop.stream", {})
    for b in range(2 * cycles // block):
        on = b % 2 == 1
        rec._flushed = rec.n  # the off block's rows are not written: every flush stays 50 rows
        rec._next_flush = k * period if on else math.inf  # off: the hook costs its comparison only
        out = times[on]
        for j in range(b // 2 * block, b // 2 * block + block):
            t0 = clock()
            cycle()
            out[j] = (clock() - t0) / 1e3
    growth = {}
    for on in (False, True, False, True):
        rec._flushed = rec.n
        rec._next_flush = k * period if on else math.inf
        tracemalloc.start()
        heap0 = tracemalloc.get_traced_memory()[0]
        for _ in range(cycles):
            cycle()
        growth[on] = tracemalloc.get_traced_memory()[0] - heap0
        tracemalloc.stop()
    rec.close_stream()
    bus.shutdown()
    return list(times[False]), list(times[True]), growth


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "config" / "default.yaml"))
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--flushes", type=int, default=2000)
    ap.add_argument("--dir", type=Path, default=ROOT / "runs" / "bench-recorder")
    ap.add_argument("--page", type=Path, help="write the figures into this results page's 'recorder' block")
    args = ap.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    cfg = load_config(args.config)
    start = load_average()
    rows = round(FLUSH_INTERVAL / cfg.period)
    print(f"== one flush of {rows} rows ({FLUSH_INTERVAL * 1e3:g} ms at {cfg.rate_hz:g} Hz) into {args.dir}")
    ctl, drive = flush_costs(args.dir, args.flushes, rows)
    print(f"  controller records ({ROW.itemsize} B/row, {rows * ROW.itemsize} B)  {stats(ctl)}")
    print(f"  emulator rows      ({plant.ROW.itemsize} B/row, {rows * plant.ROW.itemsize} B)  {stats(drive)}")
    print("== one control cycle as ControlLoop.run runs it (design_a, compact, in-memory drive), us")
    off, on, growth = cycle_times(cfg, args.dir, args.cycles)
    print(f"  streaming off   {stats(off)}")
    print(f"  streaming on    {stats(on)}   ({len(on) // rows} flushes among them)")
    print(f"  heap growth over {args.cycles} more cycles (second of two runs each): streaming off {growth[False]} B, "
          f"on {growth[True]} B")
    if args.page is not None:
        table = recorder_table({f"controller's records, {rows} rows": (rows * ROW.itemsize, ctl),
                                f"emulator's rows, {rows} rows": (rows * plant.ROW.itemsize, drive)},
                               {False: off, True: on}, growth, args.cycles)
        text = block(table, command_line("benchmarks/bench_recorder.py", sys.argv[1:]),
                     machine((start, load_average())),
                     f"A cycle: design_a, compact layout, the in-memory drive of bench_cycle.py; streaming off and "
                     f"on alternate in blocks of 1000 cycles, a flush every {rows} cycles; the heap's growth is the "
                     "second of two runs each.")
        if not publish(args.page, "recorder", text, "bench_recorder"):
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
