"""``flexrt hil`` in a subprocess, started as a user starts it: the one harness of the real-time tests that act on a
running bench (a signal, a kill, a second bench, a live client).

Its stdout and stderr are read by threads as they come; every wait is on a condition (a line printed, rows on disk,
the process ending), never a fixed sleep; the processes' pids come from the lines the bench prints. A bench of
someone else's on this machine (the bench claim refuses a second one) is waited for, as a user would.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flexrt.app.supervision.stalls import is_stall_stop
from flexrt.config import load_config
from flexrt.recording.stream import StreamError, read_stream
from tests.support.config import ROOT

CONFIG = ROOT / "config" / "default.yaml"
ENV = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
BUSY = "another bench is running"
BUSY_WAIT = 180.0  # [s] someone else's bench on this machine: wait for it (one real-time bench at a time)
PIDS = {"hub": r"flexrt hil: bus .*\bpid (\d+)\)", "emulator": r"emulator ready \(pid (\d+)\)",
        "controller": r"controller started \(pid (\d+)\)"}
POLL = 0.01  # [s] between looks at a condition
# what the bench's one line says of a stop the host made: a stall, or an emulated drive too slow for it
# (flexrt/app/supervision/stalls.py)
STALLED = ("host stall of", "host too slow")
ATTEMPTS = 3  # benches started by in_control_after_stalls, at most


class HilProcess:
    """``flexrt hil CONFIG --duration DURATION --out OUT *extra``, past the bench claim (retried while another bench
    runs) and up to its bus line. ``text``/``err``: what it printed so far on stdout/stderr."""

    def __init__(self, out: Path, duration: float = 20.0, *extra: str, config: Path = CONFIG) -> None:
        self.out = out
        self.period = load_config(config).period
        end = time.monotonic() + BUSY_WAIT
        while True:
            self._start([sys.executable, "-m", "flexrt", "hil", str(config), "--duration", repr(duration),
                         "--out", str(out), *extra])
            self.wait_until(lambda: "flexrt hil: bus" in self.text, timeout=120.0)  # the claim comes before it
            if self.proc.poll() is None or BUSY not in self.err or time.monotonic() > end:
                return
            self.finish()
            time.sleep(1.0)  # the other bench's claim: look again in a while

    def _start(self, cmd: list[str]) -> None:
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.lines: list[str] = []
        self.err_lines: list[str] = []
        assert self.proc.stdout is not None and self.proc.stderr is not None
        self._readers = [threading.Thread(target=_collect, args=(self.proc.stdout, self.lines), daemon=True),
                         threading.Thread(target=_collect, args=(self.proc.stderr, self.err_lines), daemon=True)]
        for r in self._readers:
            r.start()

    @property
    def text(self) -> str:
        return "".join(self.lines)

    @property
    def err(self) -> str:
        return "".join(self.err_lines)

    def wait_until(self, condition: Callable[[], bool], timeout: float = 120.0) -> bool:
        """Until ``condition()``: True; False if the bench ended first. AssertionError after ``timeout`` [s]."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            if self.proc.poll() is not None:
                for r in self._readers:
                    r.join(5)
                return condition()
            time.sleep(POLL)
        raise AssertionError(f"the bench never got there in {timeout:.0f} s:\n{self.text}{self.err}")

    def wait_line(self, part: str, timeout: float = 120.0) -> bool:
        """Until the bench printed a line containing ``part`` (stdout): True; False if it ended before."""
        return self.wait_until(lambda: part in self.text, timeout)

    def pid(self, who: str) -> int | None:
        """The pid of ``who`` (hub, emulator, controller) as the bench printed it; None before that line."""
        m = re.search(PIDS[who], self.text)
        return int(m.group(1)) if m else None

    def rows(self, stream: str) -> np.ndarray | None:
        """The rows of the run folder's ``stream`` on disk now (None before it has any)."""
        try:
            rows = read_stream(self.out / stream).rows
        except (StreamError, FileNotFoundError):
            return None
        return rows if len(rows) else None

    def wait_rows(self, stream: str, done: Callable[[np.ndarray], bool], timeout: float = 120.0) -> bool:
        """Until the rows of ``stream`` on disk are ``done``: True; False if the bench ended by itself before."""
        def ready() -> bool:
            rows = self.rows(stream)
            return rows is not None and bool(done(rows))
        return self.wait_until(ready, timeout)

    def in_control(self, seconds: float) -> bool:
        """Until the controller's records on disk hold ``seconds`` [s] of control (the records stream is flushed
        every 50 ms): True; False if the bench ended before."""
        return self.wait_rows("records.stream", lambda r: r["k"].max() * self.period >= seconds)

    def alive(self) -> bool:
        """The bench and every process it printed a pid of are running."""
        return self.proc.poll() is None and all(pid_alive(p) for w in PIDS if (p := self.pid(w)) is not None)

    def finish(self, timeout: float = 120.0) -> int:
        """Its exit code, once it ended by itself (killed after ``timeout`` [s]); the output read to the end."""
        try:
            code = self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            for r in self._readers:
                r.join(5)
        return code


def host_made(reaction: str) -> bool:
    """The bench's stop line names the host as its cause (:data:`STALLED`), or is a stop of the lost-communication
    kind (missed samples, the drive's RPDO or heartbeat watchdog: :func:`~flexrt.app.supervision.stalls.is_stall_stop`),
    which on this shared 2-core host also comes from a bus server or emulated drive slowed down without a freeze
    that either could prove (CI: the emulator got 33 SYNCs too late to answer them, 2026-12-24)."""
    return any(s in reaction for s in STALLED) or is_stall_stop(reaction)


def in_control_after_stalls(out: Path, seconds: float = 1.0, duration: float = 20.0, *extra: str,
                            config: Path = CONFIG) -> HilProcess:
    """A running bench (:class:`HilProcess`) with ``seconds`` [s] of control on disk and all its processes alive.
    One that ended before that on a host stall (its own one line names it) tested nothing: it runs again in
    ``OUT-again1``, ... (:attr:`HilProcess.out`), :data:`ATTEMPTS` benches in all; any other early end fails."""
    for attempt in range(ATTEMPTS):
        bench = HilProcess(out if attempt == 0 else out.with_name(f"{out.name}-again{attempt}"), duration, *extra,
                           config=config)
        if bench.in_control(seconds) and bench.alive():
            return bench
        bench.finish()
        if not host_made(bench.err):
            break
    raise AssertionError(f"the bench ended before {seconds:g} s of control:\n{bench.text}{bench.err}")


def _collect(stream, into: list[str]) -> None:
    for line in stream:
        into.append(line)


def pid_alive(pid: int) -> bool:
    """A process of this pid runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
