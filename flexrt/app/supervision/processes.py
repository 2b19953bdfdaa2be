"""The bench's child processes: each in its own process group, its output in a log file, stopped with escalation.

A :class:`Child` is started with ``start_new_session`` so that stopping it (SIGINT, then SIGTERM, then SIGKILL to
the whole group, each after :data:`STOP_TIMEOUT`) also ends anything it started. Its stdout and stderr are its log
file itself (``log_path``, opened for appending), not a pipe to us: when we die, SIGKILL included, the child's exit
path still writes its lines, and a print there cannot fail on a broken pipe before the child has saved its records.
A thread follows the file: the lines are kept, optionally echoed, and :meth:`Child.wait_ready` waits for the ready
line.

Every child dies with its parent: it gets SIGTERM (its own clean exit path) when the process that started it dies,
SIGKILL included (:mod:`flexrt.rt.lifeline`, ``PR_SET_PDEATHSIG``). Start children from the main thread.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from flexrt.errors import HilError
from flexrt.rt.lifeline import parent_death_preexec

STOP_TIMEOUT = 5.0  # [s] per signal when stopping a child
FOLLOW_POLL = 0.02  # [s] between reads of a child's log file at its end


@dataclass
class Child:
    """A child process in its own process group, its output copied to a log file (and optionally echoed)."""

    name: str
    cmd: list[str]
    log_path: Path
    echo: Callable[[str], None] | None = None
    proc: subprocess.Popen | None = None
    lines: list[str] = field(default_factory=list)
    ready: threading.Event = field(default_factory=threading.Event)
    ready_line: str | None = None
    signalled: set[int] = field(default_factory=set)  # signals already sent to the group (:meth:`send_signal`)
    _thread: threading.Thread | None = None

    def start(self, env: dict[str, str] | None = None) -> Child:
        """Start the child (unbuffered output: ``PYTHONUNBUFFERED`` is set, see :func:`child_env`)."""
        env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
        with open(self.log_path, "ab") as log:  # the child holds its own descriptor of it; ours is closed
            start = log.tell()
            self.proc = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                         start_new_session=True, env=env, preexec_fn=parent_death_preexec())
        self._thread = threading.Thread(target=self._follow, args=(start,), name=f"hil-{self.name}-output",
                                        daemon=True)
        self._thread.start()
        return self

    def _follow(self, start: int) -> None:
        """Read the log file from ``start`` as the child writes it, line by line, until the child has exited and
        everything it wrote is read."""
        assert self.proc is not None
        with open(self.log_path, "rb") as log:
            log.seek(start)
            pending = b""
            while True:
                exited = self.proc.poll() is not None  # before the read: nothing written after it is missed
                chunk = log.read()
                if chunk:
                    pending += chunk
                    *lines, pending = pending.split(b"\n")
                    for line in lines:
                        self._line(line.decode(errors="replace"))
                elif exited:
                    break
                else:
                    time.sleep(FOLLOW_POLL)
            if pending:
                self._line(pending.decode(errors="replace"))

    def _line(self, text: str) -> None:
        self.lines.append(text)
        if self.ready_line is not None and text.strip() == self.ready_line:
            self.ready.set()
        if self.echo is not None:
            self.echo(text)

    def wait_ready(self, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not self.ready.wait(0.05):
            if self.proc is not None and self.proc.poll() is not None:
                raise HilError(f"{self.name} exited with code {self.proc.returncode} before it was ready"
                               f"{self._last_line()}")
            if time.monotonic() > end:
                raise HilError(f"{self.name} not ready after {timeout:g} s{self._last_line()}")

    def _last_line(self) -> str:
        return f": {self.lines[-1]}" if self.lines else ""

    def wait(self, timeout: float) -> int | None:
        assert self.proc is not None
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def send_signal(self, sig: int) -> None:
        """Send ``sig`` to the process group now, if the child runs and has not had it yet (safe in a signal
        handler: one system call, no lock)."""
        if self.proc is None or sig in self.signalled or self.proc.returncode is not None:
            return
        self.signalled.add(sig)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, sig)

    def stop(self, first: int = signal.SIGINT, timeout: float = STOP_TIMEOUT) -> int | None:
        """Signal the process group (``first``, then SIGTERM, then SIGKILL; a signal already sent with
        :meth:`send_signal` is not sent again, only waited for); reap; returns the exit code."""
        if self.proc is None:
            return None
        for sig in (first, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            self.send_signal(sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)  # anything the child left in its group
        if self._thread is not None:
            self._thread.join(2.0)
        return self.proc.returncode


def child_env() -> dict[str, str]:
    """The children import flexrt and emulator from this checkout."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def place_process(pid: int, cpu: int | None, priority: int, name: str, say: Callable[[str], None]) -> None:
    """Pin ``pid`` (its main thread; threads it starts later inherit) to ``cpu`` and run it under SCHED_FIFO
    ``priority`` (0: leave the normal scheduler); a refusal is noted and the bench goes on."""
    if cpu is not None:
        try:
            os.sched_setaffinity(pid, {cpu})
        except (OSError, ValueError, AttributeError) as e:
            say(f"flexrt hil: note: {name} not pinned to CPU {cpu} ({e})")
    if priority > 0:
        try:
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as e:
            say(f"flexrt hil: note: {name} stays under the normal scheduler ({e})")
