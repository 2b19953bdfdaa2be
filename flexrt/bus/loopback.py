"""The embedded loopback bus: a server process on 127.0.0.1 speaking python-can-remote's protocol.

Used where no SocketCAN ``vcan0`` exists. :class:`LoopbackServer` starts the process in its own process group (so
it is stopped with everything it started) on a free port; every client opens
``can.Bus(interface="remote", channel=server.url)``.

The process is ``python -m flexrt.bus.loopback --channel NAME --port P [--log bus.log] [--stock]``: the
single-threaded hub of :mod:`flexrt.bus.wshub` by default, or python-can-remote's own threaded server
(:mod:`flexrt.bus.stock_server`). With ``--log`` it writes every frame it forwards (candump -L format for
``.log``); the hub's log is a flight recorder (:mod:`flexrt.bus.framelog`: on disk within 50 ms, readable after
a SIGKILL). SIGTERM/SIGINT: the log is flushed and closed, exit 0.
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
from flexrt.rt.lifeline import parent_death_preexec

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
    """The loopback server process bound to 127.0.0.1 on a free port, as a context manager.

    ``url`` is the channel for ``can.Bus(interface="remote", channel=url)``. ``log`` receives the server's output
    (default: discarded); ``bus_log`` (a ``.log`` path): the server process writes every frame there (candump -L).
    ``stock``: python-can-remote's own threaded server instead of the hub.
    """

    def __init__(self, name: str | None = None, port: int | None = None, log: Path | None = None,
                 start_timeout: float = 10.0, bus_log: Path | None = None, stock: bool = False) -> None:
        self.name = name or f"flexrt-{os.getpid()}"
        self.port = port or free_port()
        self.log = log
        self.bus_log = bus_log
        self.start_timeout = start_timeout
        self.stock = stock
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}/"

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> LoopbackServer:
        cmd = [sys.executable, "-m", "flexrt.bus.loopback", "--channel", self.name, "--port", str(self.port)]
        if self.bus_log is not None:
            cmd += ["--log", str(self.bus_log)]
        if self.stock:
            cmd.append("--stock")
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        out = open(self.log, "ab") if self.log is not None else subprocess.DEVNULL  # noqa: SIM115
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                         start_new_session=True, env=env,
                                         preexec_fn=parent_death_preexec())  # dies with its parent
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


# ---------------------------------------------------------------------------------------------- the server process


def serve(channel: str, port: int, log: Path | None = None, host: str = HOST, stock: bool = False) -> int:
    """The loopback bus on ``host:port``: the single-threaded hub (default) or python-can-remote's own server.

    Both speak python-can-remote's protocol to its stock ``RemoteBus`` clients; ``log`` receives every frame
    (candump -L). Returns the exit code (0 after SIGTERM / SIGINT).
    """

    def on_signal(signum: int, frame: object) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGHUP, on_signal)
    if not stock:
        from flexrt.bus.framelog import FrameLog
        from flexrt.bus.wshub import WebsocketHub

        frame_log = FrameLog(log) if log is not None else None
        hub = WebsocketHub(host, port, f"flexrt loopback hub on ws://{host}:{port}/", frame_log)
        print(f"flexrt loopback: hub on ws://{host}:{port}/" + (f", bus log {log}" if log is not None else ""),
              flush=True)
        try:
            hub.serve()
        except SystemExit:
            pass
        finally:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            hub.close()
            if frame_log is not None:
                frame_log.close()
        return 0
    from flexrt.bus.stock_server import serve_stock

    return serve_stock(channel, port, log, host)


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m flexrt.bus.loopback", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--channel", required=True, help="virtual channel name")
    p.add_argument("--port", type=int, required=True, help="TCP port on 127.0.0.1")
    p.add_argument("--log", type=Path, default=None, help="bus log file (candump -L format for .log)")
    p.add_argument("--stock", action="store_true", help="python-can-remote's own threaded server instead of the hub")
    args = p.parse_args(argv)
    return serve(args.channel, args.port, args.log, stock=args.stock)


if __name__ == "__main__":
    sys.exit(main())
