"""Process entry: ``python -m emulator CONFIG [--interface I] [--channel C] [--record PATH] [--clock M] [--node-id N]
[--eds FILE]`` (``flexrt-emulator``). ``--eds`` plays that EDS/DCF instead of ``drive.eds`` of the config.

Prints ``flexrt-emulator: ready`` (one line, flushed) once it listens on the bus. SIGINT/SIGTERM/SIGHUP: torque to
zero, record written, exit 0. With ``--record``, the record is also streamed to disk as the run goes (``.stream``
beside it, :mod:`emulator.record`), readable after a SIGKILL. Exit codes: 2 configuration error, 5 bus error.

Host stalls: a gap in the process's own scheduling (wall time between two turns of the receive loop beyond the
longest wait, less the CPU time the turn used) of :data:`GAP_NOTE` or more is said in one line,
``flexrt-emulator: loop gap of 48.1 ms ending at 1234.567890 s (monotonic)``. CLOCK_MONOTONIC is the machine's,
so the supervisor can tell whether the controller was frozen over the same interval. So is a run of
:data:`LATE_NOTE` or more SYNCs in a row the drive got too late to answer (a newer SYNC already waiting, or past
``emulator.reply_deadline_fraction``: :meth:`emulator.syncclock.SyncClock.too_late`), when an answered SYNC ends
it or the process ends inside it: ``flexrt-emulator: 25 SYNCs in a row reached the drive too late to answer, the
last at 1234.567890 s (monotonic)`` (:class:`LateRun`).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

import can

from emulator.drive import DriveNode
from emulator.faultplayer import FaultPlayer
from emulator.record import stream_path
from flexrt.config import load_config
from flexrt.errors import BusError, ConfigError

READY_LINE = "flexrt-emulator: ready"
POLL_TIMEOUT = 0.005  # [s] longest wait in the receive loop (timers and the stop flag are checked this often)
GAP_NOTE = 0.010  # [s] a scheduling gap of the receive loop this long or longer is said (a host stall)
GAP_LINE = "flexrt-emulator: loop gap of {ms:.1f} ms ending at {end:.6f} s (monotonic)"
LATE_NOTE = 3  # SYNCs in a row too late to answer: a run this long or longer is said
LATE_LINE = ("flexrt-emulator: {n} SYNCs in a row reached the drive too late to answer, the last at {end:.6f} s "
             "(monotonic)")


class LateRun:
    """Follows the drive's counts of SYNCs (``syncs``) and of those too late to answer (``unanswered_syncs``) after
    each turn of the receive loop; :meth:`update` returns the line of a run of :data:`LATE_NOTE` or more that an
    answered SYNC ended, :meth:`close` that of a run still open."""

    def __init__(self) -> None:
        self.syncs = self.late = self.run = 0
        self.end = 0.0  # [s, CLOCK_MONOTONIC] the turn that brought the run's last late SYNC

    def update(self, syncs: int, late: int, now: float) -> str | None:
        new_syncs, new_late = syncs - self.syncs, late - self.late
        self.syncs, self.late = syncs, late
        line = None
        if new_syncs > new_late and self.run:  # a SYNC of this turn was answered: the run before it ends
            line = self.close()
        if new_late:
            self.run, self.end = self.run + new_late, now
        return line

    def close(self) -> str | None:
        n, self.run = self.run, 0
        return LATE_LINE.format(n=n, end=self.end) if n >= LATE_NOTE else None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flexrt-emulator", description="Emulated CiA 402 drive with the flexible-joint "
                                "plant, on a python-can bus.")
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--interface", help="python-can interface (default: bus.interface of the config)")
    p.add_argument("--channel", help="python-can channel (default: bus.channel of the config)")
    p.add_argument("--record", metavar="PATH", help="write the record (.npz) here on exit; it is streamed as the run "
                   "goes to PATH with suffix .stream")
    p.add_argument("--clock", choices=("wall", "sync"), help="plant clock (default: emulator.clock of the config)")
    p.add_argument("--node-id", type=int, help="CANopen node id (default: drive.node_id of the config)")
    p.add_argument("--eds", metavar="FILE", help="the drive's EDS or DCF to play (default: drive.eds of the config, "
                   "else the emulator's own)")
    return p


class _OneLineFormatter(logging.Formatter):
    """Log records as single lines on stderr (no tracebacks: a hostile frame is an event, not a crash)."""

    def format(self, record: logging.LogRecord) -> str:
        return f"flexrt-emulator: {record.levelname.lower()}: {record.name}: {record.getMessage()}"


def _setup_logging() -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLineFormatter())
    logging.basicConfig(level=logging.WARNING, handlers=[handler])


def _open_bus(interface: str, channel: str | None, options: dict) -> can.BusABC:
    try:
        return can.Bus(interface=interface, channel=channel, **options)
    except Exception as e:  # python-can raises many kinds here (CanError, OSError, ValueError, ImportError...)
        raise BusError(f"cannot open bus {interface}:{channel}: {e}") from e


def _stream(drive: DriveNode, record: str) -> None:
    """The flight recorder: the record streamed beside ``record`` as the run goes (plant.npz -> plant.stream)."""
    path = stream_path(record)
    if drive.recorder is None:
        return
    try:
        drive.recorder.stream_to(path, {"period": drive.period, "clock": drive.clock_mode, "node_id": drive.node_id})
    except OSError as e:
        print(f"flexrt-emulator: cannot stream the record to {path}: {e.strerror or e}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    _setup_logging()
    try:
        cfg = load_config(args.config)
        eds = Path(args.eds).resolve() if args.eds else None
        if eds is not None and not eds.is_file():
            raise ConfigError(f"--eds: no such file: {args.eds}")
        interface = args.interface or cfg.bus.interface
        channel = args.channel if args.channel is not None else cfg.bus.channel
        if interface == "auto":
            raise ConfigError("bus.interface: 'auto' is resolved by the orchestrator; pass --interface")
        bus = _open_bus(interface, channel, dict(cfg.bus.options))
    except (ConfigError, BusError) as e:
        print(f"flexrt-emulator: {e}", file=sys.stderr)
        return e.exit_code
    stop = False

    def on_signal(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    rc = 0
    drive: DriveNode | None = None
    late = LateRun()
    try:
        player = FaultPlayer(cfg.faults.drive_side(), bus)  # faults.schedule (emulator.faultplayer); none: bus as is
        drive = DriveNode(cfg, player.bus, clock_mode=args.clock, node_id=args.node_id, eds=eds)
        player.attach(drive)
        if args.record:
            _stream(drive, args.record)
        drive.start()
        gc.collect()
        gc.freeze()  # start-up objects never scanned again: no multi-ms full collections in the loop
        print(READY_LINE, flush=True)
        wall, cpu = time.monotonic(), time.thread_time()
        counts = drive.counters
        while not stop:
            player.poll(POLL_TIMEOUT)
            now, used = time.monotonic(), time.thread_time()
            gap = (now - wall) - (used - cpu) - POLL_TIMEOUT  # neither waiting nor running: not scheduled
            if gap >= GAP_NOTE:
                print(GAP_LINE.format(ms=gap * 1e3, end=now), flush=True)
            ended = late.update(counts.syncs, counts.unanswered_syncs, now)
            if ended is not None:
                print(ended, flush=True)
            wall, cpu = now, used
    except ConfigError as e:
        print(f"flexrt-emulator: {e}", file=sys.stderr)
        rc = e.exit_code
    except Exception as e:  # the bus failed under us (server gone, interface down)
        print(f"flexrt-emulator: bus error: {e}", file=sys.stderr)
        rc = BusError.exit_code
    finally:
        open_run = late.close()
        if open_run is not None:  # the run went on up to the end (the master stopped inside it)
            print(open_run, flush=True)
        if drive is not None:
            drive.shutdown()
            if drive.recorder is not None:
                drive.recorder.on_tick(drive, drive.clock())  # the torque off at exit, in the record too
            if args.record:
                try:
                    drive.save_record(args.record)
                except OSError as e:
                    print(f"flexrt-emulator: cannot write record {args.record}: {e}", file=sys.stderr)
                    rc = rc or 1
        with contextlib.suppress(Exception):  # a remote bus whose server is gone may fail to close
            bus.shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
