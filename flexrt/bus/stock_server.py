"""python-can-remote's own server as the loopback bus (``python -m flexrt.bus.loopback --stock``).

``can_remote.server.RemoteServer`` on a ``virtual`` backend, run in-process, with three changes that leave the
protocol untouched: its websocket reads are buffered (:func:`buffered_websocket_reads`), the virtual bus's sends
are serialised so that every client sees one bus order (:func:`serialised_virtual_sends`), and, with a log, every
frame goes to the hub's flight-recorder log (:class:`flexrt.bus.framelog.FrameLog`) fed from a ``virtual`` Bus on
the same channel inside the process (:class:`_BatchLogger`, drained and flushed every :data:`LOG_BATCH` s rather
than woken per frame). A client's
``receive_own_messages`` reaches its virtual bus unchanged (the server passes the bus request's config on), so
it gets its own frames back at their place in that order. Periodic tasks are python-can's threaded ones on the
virtual bus (the stock server's); unlike the hub's, they catch up in a burst after a stall, and a ``periodic_stop``
for an id the server is not running drops the connection. The default loopback bus
is the single-threaded hub (:mod:`flexrt.bus.wshub`); docs/design.md ("On the bus") says why.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from pathlib import Path
from typing import Any

LOG_BATCH = 0.02  # [s] between drains of the in-process bus log
SWITCH_INTERVAL = 0.0002  # [s] GIL switch interval of the server process (default 5 ms)


class _BatchLogger:
    """Every frame on the in-process virtual channel into a :class:`~flexrt.bus.framelog.FrameLog`, drained and
    flushed every ``LOG_BATCH`` s (so this log too is on disk within ~``LOG_BATCH`` s and survives a SIGKILL)."""

    def __init__(self, channel: str, path: Path) -> None:
        import threading

        import can

        from flexrt.bus.framelog import FrameLog

        self._bus = can.Bus(interface="virtual", channel=channel)
        self._writer = FrameLog(path)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flexrt-bus-log", daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        recv, write = self._bus.recv, self._writer.message
        while (msg := recv(0.0)) is not None:
            write(msg)
        self._writer.flush()

    def _run(self) -> None:
        while not self._stop.wait(LOG_BATCH):
            self._drain()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        with contextlib.suppress(Exception):
            self._drain()
        with contextlib.suppress(Exception):
            self._writer.close()  # flushes and closes the file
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


def serialised_virtual_sends() -> None:
    """One bus order for all clients of the stock server: ``VirtualBus.send`` under one process-wide lock.

    ``VirtualBus.send`` stamps a frame, then puts a copy into each receiver's queue in turn, with no lock. Two
    server threads sending at once (two clients, or a client and a periodic task) therefore reach two receivers
    in opposite orders, and the stamps need not follow the order either (seen in ``tests/bus/test_hub_echo.py``).
    Under the lock a send's stamp and its puts are one step. The queues are unbounded, so it never waits inside.
    """
    import threading

    from can.interfaces import virtual

    if getattr(virtual.VirtualBus, "_flexrt_serialised", False):
        return
    plain_send = virtual.VirtualBus.send
    lock = threading.Lock()

    def send(self: Any, msg: Any, timeout: float | None = None) -> None:
        with lock:
            plain_send(self, msg, timeout)

    virtual.VirtualBus.send = send  # type: ignore[method-assign]
    virtual.VirtualBus._flexrt_serialised = True  # type: ignore[attr-defined]


def serve_stock(channel: str, port: int, log: Path | None, host: str) -> int:
    """Serve until SIGTERM / SIGINT (the caller installed handlers raising SystemExit); returns 0."""
    from can_remote.server import RemoteServer

    sys.setswitchinterval(SWITCH_INTERVAL)
    buffered_websocket_reads()
    serialised_virtual_sends()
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
