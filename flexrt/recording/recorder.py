"""The recorder process: a run folder's flight-recorder files followed into its ``run.mcap``, and the live view.

``python -m flexrt.recording.recorder RUN_DIR [--live PORT]`` (started by ``flexrt hil`` and ``flexrt run``, never
by hand) follows ``records.stream`` (the controller), ``plant.stream`` (the emulator) and ``bus.log`` (the hub) as
their writers append to them (:mod:`flexrt.recording.tail`), and every :data:`POLL` writes what they gained to
``RUN_DIR/run.mcap`` (:mod:`flexrt.recording.mcaprun`) as one flushed chunk. The writers flush every 50 ms, so a
row is in the file within ~100 ms of its cycle, and what a SIGKILLed writer had flushed still gets there. With
``--live`` it also serves the same channels, decimated to :data:`flexrt.recording.live.LIVE_HZ`, over Foxglove's
WebSocket protocol (:mod:`flexrt.recording.live`).

The control loop never waits for this process: it only appends to its stream; this process runs at normal priority,
so a slow disk, a slow client or this process's death cost the cycle nothing. SIGINT or SIGTERM end it: a last
read after :data:`SETTLE` (the writers' last flushes), then the file's summary. A failing write (a full disk) ends
the recording with one line; the live view goes on.
"""

from __future__ import annotations

import argparse
import getpass
import platform
import resource
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from importlib import metadata as pkgmeta
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.recording import cdr, mcaprun, plant
from flexrt.recording.tail import FRAME_DOCS, CandumpTail, StreamTail

READY = "flexrt-recorder: ready"
POLL = 0.05  # [s] between two reads of the files (each a chunk of the MCAP)
SETTLE = 0.15  # [s] after the stop request, before the last read: the writers' last flushes
RECORDS_STREAM, PLANT_STREAM, BUS_LOG = "records.stream", "plant.stream", "bus.log"


def run_metadata(run_dir: Path) -> dict[str, str]:
    """flexrt's version and commit, the host, the versions of the bus stack: the file's ``flexrt`` metadata."""
    import flexrt

    def version(dist: str) -> str:
        try:
            return pkgmeta.version(dist)
        except pkgmeta.PackageNotFoundError:
            return "not installed"

    root = Path(flexrt.__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return {"flexrt_version": version("flexrt"), "flexrt_commit": commit, "host": socket.gethostname(),
            "user": getpass.getuser(), "platform": platform.platform(), "python": platform.python_version(),
            "python_can": version("python-can"), "canopen": version("canopen"), "numpy": version("numpy"),
            "mcap": version("mcap"), "run_dir": str(run_dir), "started_unix": repr(time.time())}


def _to_unix_ns(mono: np.ndarray, meta: dict[str, Any]) -> np.ndarray:
    """Monotonic stamps [s] of a stream's writer as Unix time [ns] (its header's clock pair)."""
    offset = float(meta.get("opened_unix", 0.0)) - float(meta.get("opened_monotonic", 0.0))
    return np.round((mono + offset) * 1e9).astype(np.int64)


Derived = tuple[str, np.ndarray, np.ndarray, dict[str, str], dict[str, Any]]  # topic, rows, log ns, docs, meta
Derive = Callable[[np.ndarray, np.ndarray], list[Derived]]  # records rows and their log times -> more channels


class RunRecorder:
    """The run folder's tails and its MCAP writer (None once a write failed: ``error`` says why)."""

    def __init__(self, run_dir: Path, out: Path, log: Any = print, derive: Derive | None = None) -> None:
        self.run_dir = run_dir
        self.log = log
        self.derive = derive
        config = run_dir / "config.yaml"
        self.writer: mcaprun.RunWriter | None = mcaprun.RunWriter(
            out, run_metadata(run_dir), config.read_text() if config.exists() else None)
        self.error: str | None = None
        self.records = StreamTail(run_dir / RECORDS_STREAM)
        self.plant = StreamTail(run_dir / PLANT_STREAM)
        self.bus = CandumpTail(run_dir / BUS_LOG)
        self._last_stamp = (0, np.nan)  # (cycle, monotonic [s]) of the last records row with a SYNC stamp

    def poll(self, live: Any = None) -> int:
        """Read what the files gained, write it as one chunk, hand the decimated rows to ``live``; rows read."""
        got: list[tuple[str, np.ndarray, np.ndarray, dict[str, str], dict[str, Any]]] = []
        rows = self.records.read()
        if rows is not None and len(rows):
            ns = self._records_times(rows)
            got.append((mcaprun.TOPIC_RECORDS, rows, ns, self.records.meta.get("docs", {}),
                        {k: v for k, v in self.records.meta.items() if k != "docs"}))
            if self.derive is not None:
                got += self.derive(rows, ns)
        rows = self.plant.read()
        if rows is not None and len(rows):
            ns = _to_unix_ns(rows["wall"], self.plant.meta)
            sync = rows["kind"] == plant.KIND_SYNC
            got.append((mcaprun.TOPIC_PLANT, rows[sync], ns[sync], plant.DOCS, self.plant.meta))
            if not sync.all():
                got.append((mcaprun.TOPIC_EVENTS, rows[~sync], ns[~sync], plant.DOCS, self.plant.meta))
        frames = self.bus.read()
        if len(frames):
            got.append((mcaprun.TOPIC_CAN, frames, np.round(frames["timestamp"] * 1e9).astype(np.int64), FRAME_DOCS,
                        {}))
        if self.writer is not None and got:
            try:
                for topic, r, ns, docs, meta in got:
                    self.writer.write(self.writer.channel(topic, r.dtype, docs, meta, meta.get("schema")), r, ns)
                self.writer.flush()
            except OSError as e:
                self.error = f"{self.writer.path}: {e.strerror or e}"
                self.log(f"flexrt-recorder: recording stopped: {self.error}")
                self.writer = None
        if live is not None:
            for topic, r, ns, docs, meta in got:
                live.publish(topic, r, ns, docs, float(meta.get("period", 0.001)),
                             (meta["schema"], cdr.schema(r.dtype, docs)) if "schema" in meta else None)
        return sum(len(g[1]) for g in got)

    def _records_times(self, rows: np.ndarray) -> np.ndarray:
        """Each row's SYNC stamp (just before it was sent) on Unix time [ns]; a row without one (a coasted cycle):
        the last stamp before it plus its cycles' nominal periods."""
        period = float(self.records.meta.get("period", 0.001))
        mono, cycles = rows["sync_before"], rows["cycle"]
        valid = np.isfinite(mono)
        last = np.maximum.accumulate(np.where(valid, np.arange(len(rows)), -1))
        c0, m0 = self._last_stamp
        if not np.isfinite(m0):
            c0, m0 = int(cycles[0]), float(self.records.meta.get("opened_monotonic", 0.0))
        base_m = np.where(last >= 0, mono[np.maximum(last, 0)], m0)
        base_c = np.where(last >= 0, cycles[np.maximum(last, 0)], c0)
        out = np.where(valid, mono, base_m + (cycles - base_c) * period)
        self._last_stamp = (int(cycles[-1]), float(out[-1]))
        return _to_unix_ns(out, self.records.meta)

    def close(self) -> None:
        for tail in (self.records, self.plant, self.bus):
            tail.close()
        if self.writer is not None:
            try:
                self.writer.close()
            except OSError as e:
                self.log(f"flexrt-recorder: summary not written: {e.strerror or e}")


def main(argv: list[str] | None = None, derive: Callable[[Path], Derive | None] | None = None) -> int:
    """The process; ``derive(run_dir)``: channels made from the records as they come (``/tracking``), or None."""
    p = argparse.ArgumentParser(prog="python -m flexrt.recording.recorder", description=__doc__)
    p.add_argument("run_dir", type=Path)
    p.add_argument("--live", type=int, default=None, metavar="PORT", help="serve the live view on 127.0.0.1:PORT")
    args = p.parse_args(argv)
    stop: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        stop.append(signum)

    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, on_signal)
    say = _say
    began = time.monotonic()
    try:
        rec = RunRecorder(args.run_dir, args.run_dir / mcaprun.FILE, say,
                          derive(args.run_dir) if derive is not None else None)
    except OSError as e:
        say(f"flexrt-recorder: cannot write {args.run_dir / mcaprun.FILE}: {e.strerror or e}")
        return 1
    live = None
    if args.live is not None:
        from flexrt.recording.live import LiveView, LiveViewError

        try:
            live = LiveView(args.live)
        except LiveViewError as e:
            say(f"flexrt-recorder: live view off: {e}")
    say(f"flexrt-recorder: writing {rec.writer.path if rec.writer else ''}"
        + (f", live view on ws://127.0.0.1:{args.live}" if live is not None else ""))
    say(READY)
    try:
        while not stop:
            start = time.monotonic()
            rec.poll(live)
            time.sleep(max(0.0, POLL - (time.monotonic() - start)))
        time.sleep(SETTLE)
        while rec.poll(live):
            pass
    finally:
        rec.close()
        if live is not None:
            live.close()
    counts = {t: c.count for t, c in rec.writer.channels.items()} if rec.writer else {}
    use = resource.getrusage(resource.RUSAGE_SELF)
    say(f"flexrt-recorder: {args.run_dir / mcaprun.FILE}: " + (", ".join(f"{t} {n}" for t, n in counts.items())
                                                               or "no messages")
        + f"; CPU {use.ru_utime + use.ru_stime:.2f} s in {time.monotonic() - began:.1f} s"
        + (f"; {rec.error}" if rec.error else ""))
    return 0


def _say(text: str) -> None:
    print(text, flush=True)


if __name__ == "__main__":
    sys.exit(main())
