"""The embedded loopback bus: a hub speaking python-can-remote's protocol on 127.0.0.1 for several processes.

Used when no SocketCAN ``vcan0`` exists. The server runs as its own process (in its own process group, so it
can be stopped with everything it started); clients connect with ``interface="remote"`` and
``channel="ws://127.0.0.1:PORT/"``.

The process is ``python -m flexrt.bus.loopback --channel NAME --port P [--log bus.log]``: python-can-remote's own
``can_remote.server.RemoteServer`` (virtual backend) run in-process, plus, with ``--log``, the bus log (a
``can.Logger``, candump -L format) fed from a ``virtual`` Bus on the same channel inside that process. The server
forwards every frame to every websocket client through per-client threads, so each extra client costs every
frame's latency (~250 us p50 each on the 2-vCPU VM); the in-process logger costs no websocket client and drains
its queue in batches (one thread wake-up per ``LOG_BATCH`` s, not one per frame). SIGTERM/SIGINT: the log is
drained, flushed and closed, exit 0.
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
from typing import Any

from flexrt.errors import BusError

HOST = "127.0.0.1"
LOG_BATCH = 0.02  # [s] between drains of the in-process bus log
SWITCH_INTERVAL = 0.0002  # [s] GIL switch interval of the server process (default 5 ms)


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
    (default: discarded); ``bus_log`` (a ``.log`` path): the server process writes every frame there (candump -L).
    """

    def __init__(self, name: str | None = None, port: int | None = None, log: Path | None = None,
                 start_timeout: float = 10.0, bus_log: Path | None = None) -> None:
        self.name = name or f"flexrt-{os.getpid()}"
        self.port = port or free_port()
        self.log = log
        self.bus_log = bus_log
        self.start_timeout = start_timeout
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
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        out = open(self.log, "ab") if self.log is not None else subprocess.DEVNULL  # noqa: SIM115
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                         start_new_session=True, env=env)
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


class _BatchLogger:
    """Every frame on the in-process virtual channel into a ``can.Logger``, drained every ``LOG_BATCH`` s."""

    def __init__(self, channel: str, path: Path) -> None:
        import threading

        import can

        self._bus = can.Bus(interface="virtual", channel=channel)
        self._writer = can.Logger(str(path))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flexrt-bus-log", daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        recv, write = self._bus.recv, self._writer
        while (msg := recv(0.0)) is not None:
            write(msg)

    def _run(self) -> None:
        while not self._stop.wait(LOG_BATCH):
            self._drain()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        with contextlib.suppress(Exception):
            self._drain()
        with contextlib.suppress(Exception):
            self._writer.stop()  # flushes and closes the file
        with contextlib.suppress(Exception):
            self._bus.shutdown()


def buffered_websocket_reads() -> None:
    """Server side: read each client's socket in chunks instead of 3-4 small ``recv_into`` per frame.

    python-can-remote's ``WebSocket`` reads a frame as header, mask and payload with one system call each; every
    call releases and re-takes the GIL, which the server's other threads (two per client) then contend for. The
    frames and the protocol are unchanged; only the server process's reading is buffered (``wait`` knows about
    the buffer).
    """
    from can_remote import websocket as ws

    if getattr(ws.WebSocket, "_flexrt_buffered", False):
        return
    plain_wait = ws.WebSocket.wait

    def read_exactly(self: Any, n: int) -> bytearray:
        buf = self.__dict__.setdefault("_flexrt_rbuf", bytearray())
        while len(buf) < n:
            chunk = self.socket.recv(65536)
            if not chunk:
                raise ws.WebsocketClosed(1006, "Socket closed unexpectedly")
            buf += chunk
        out = buf[:n]
        del buf[:n]
        return out

    def wait(self: Any, timeout: float | None = None) -> bool:
        if self.__dict__.get("_flexrt_rbuf"):
            return True
        return plain_wait(self, timeout)

    ws.WebSocket._read_exactly = read_exactly
    ws.WebSocket.wait = wait
    ws.WebSocket._flexrt_buffered = True


def serve(channel: str, port: int, log: Path | None = None, host: str = HOST, stock: bool = False) -> int:
    """The loopback bus on ``host:port``: the single-threaded hub (default) or python-can-remote's own server.

    Both speak python-can-remote's protocol to its stock ``RemoteBus`` clients; ``log`` receives every frame
    (candump -L). The hub (:mod:`flexrt.bus.wshub`) forwards in one thread; ``stock`` runs
    ``can_remote.server.RemoteServer`` (virtual backend, two threads per client) with the in-process logger.
    """

    def on_signal(signum: int, frame: object) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if not stock:
        from flexrt.bus.wshub import WebsocketHub, frame_logger

        on_frame, close_log = frame_logger(str(log)) if log is not None else (None, None)
        hub = WebsocketHub(host, port, f"flexrt loopback hub on ws://{host}:{port}/", on_frame)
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
            if close_log is not None:
                close_log()
        return 0
    from can_remote.server import RemoteServer

    sys.setswitchinterval(SWITCH_INTERVAL)
    buffered_websocket_reads()
    logger = _BatchLogger(channel, log) if log is not None else None
    server = None
    try:
        server = RemoteServer(host, port, channel=channel, interface="virtual")
        print(f"flexrt loopback: python-can-remote server on ws://{host}:{port}/ (virtual channel {channel!r})"
              + (f", bus log {log}" if log is not None else ""), flush=True)
        server.serve_forever(poll_interval=0.5)
    except SystemExit:
        pass
    finally:
        # block further signals while the log is closed
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if logger is not None:
            logger.close()
        if server is not None:
            with contextlib.suppress(Exception):
                server.server_close()
    return 0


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
