"""An embedded python-can-remote server: a shared ``virtual`` CAN bus on 127.0.0.1 for several processes.

Used when no SocketCAN ``vcan0`` exists. The server runs as its own process (in its own process group, so it
can be stopped with everything it started); clients connect with ``interface="remote"`` and
``channel="ws://127.0.0.1:PORT/"``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from flexrt.errors import BusError

HOST = "127.0.0.1"


def free_port(host: str = HOST) -> int:
    """A TCP port on ``host`` that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_for_port(host: str, port: int, timeout: float, proc: subprocess.Popen | None = None) -> None:
    """Block until a TCP connection to ``host:port`` succeeds; BusError after ``timeout`` [s] or if ``proc`` dies."""
    end = time.monotonic() + timeout
    while True:
        if proc is not None and proc.poll() is not None:
            raise BusError(f"loopback CAN server exited with code {proc.returncode} before accepting connections")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            if time.monotonic() > end:
                raise BusError(f"loopback CAN server on {host}:{port} not accepting after {timeout:.1f} s") from None
            time.sleep(0.02)


def stop_process_group(proc: subprocess.Popen, timeout: float = 3.0) -> int | None:
    """SIGTERM the process group of ``proc`` (started with ``start_new_session=True``), SIGKILL after ``timeout``.

    Returns the exit code (None if it could not be reaped). Never raises for an already finished process.
    """
    if proc.poll() is None:
        _signal_group(proc, signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            _signal_group(proc, signal.SIGKILL)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                return None
    # children left behind in the group (the process itself has exited)
    _signal_group(proc, signal.SIGKILL)
    return proc.returncode


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)


class LoopbackServer:
    """``python -m can_remote -i virtual`` bound to 127.0.0.1 on a free port, as a context manager.

    ``url`` is the channel for ``can.Bus(interface="remote", channel=url)``. ``log`` receives the server's output
    (default: discarded).
    """

    def __init__(self, name: str | None = None, port: int | None = None, log: Path | None = None,
                 start_timeout: float = 10.0) -> None:
        self.name = name or f"flexrt-{os.getpid()}"
        self.port = port or free_port()
        self.log = log
        self.start_timeout = start_timeout
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}/"

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> LoopbackServer:
        cmd = [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", self.name, "-H", HOST, "-p", str(self.port)]
        out = open(self.log, "ab") if self.log is not None else subprocess.DEVNULL  # noqa: SIM115
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                         start_new_session=True)
        except OSError as e:
            raise BusError(f"cannot start the loopback CAN server: {e}") from None
        finally:
            if out is not subprocess.DEVNULL:
                out.close()
        try:
            wait_for_port(HOST, self.port, self.start_timeout, self.proc)
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        code = stop_process_group(self.proc)
        return code

    def __enter__(self) -> LoopbackServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
