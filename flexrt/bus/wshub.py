"""A single-threaded hub speaking python-can-remote's websocket protocol: the loopback CAN bus of the bench.

Clients are python-can-remote's own ``RemoteBus`` (``can.Bus(interface="remote", channel="ws://127.0.0.1:P/")``),
unchanged. The hub waits on all client sockets with one ``selectors`` loop and writes each frame straight to the
other clients' sockets, in the order received, with the server-side ``can_filters`` of each client's bus request
applied, and optionally hands it to a frame log (:class:`flexrt.bus.framelog.FrameLog`). Unlike the stock server
(two threads per client, see docs/design.md "On the bus") no frame crosses a thread.

The wire format is :mod:`flexrt.bus.wsproto`. Served events: ``bus_request`` (answered ``bus_response``; its
config's ``can_filters`` and ``receive_own_messages`` are honoured), ``message`` (a JSON frame),
``periodic_start`` / ``periodic_stop`` (:mod:`flexrt.bus.periodic`: frames on an absolute grid of the monotonic
clock, scheduled inside this loop, ended by a stop for their arbitration id, their duration, or their client
leaving). Anything else is answered with an ``error`` event.

Bus order: the hub stamps each frame with its own receive time (``time.time()``, as a virtual bus does) and writes
it to every recipient before it reads the next one, so all clients see one order. A client that asked for
``receive_own_messages`` gets its own frames back at their place in that order, with the same stamp. A periodic
frame is forwarded and stamped exactly like a frame its client sent at its deadline.
"""

from __future__ import annotations

import contextlib
import json
import selectors
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import count
from typing import Any, Protocol

from flexrt.bus import wsproto as wp
from flexrt.bus.periodic import PeriodicTasks

SEND_TIMEOUT = 0.5  # [s] a client that does not drain its socket for this long is dropped
FD_LIMIT = 1024  # select(2) handles descriptors below FD_SETSIZE only


class FrameSink(Protocol):
    """What the hub logs to: called per frame; flushed by :meth:`tick`, no later than :meth:`deadline`."""

    def __call__(self, ts: float, arb_id: int, dlc: int, flags: int, body: bytes) -> None: ...
    def deadline(self) -> float | None: ...
    def tick(self, now: float) -> None: ...


@dataclass(eq=False)
class _Client:
    sock: socket.socket
    addr: str
    cid: int
    rbuf: bytearray = field(default_factory=bytearray)
    upgraded: bool = False
    joined: bool = False  # bus request answered
    echo: bool = False  # receive_own_messages
    filters: list[tuple[int, int, bool | None]] | None = None

    def accepts(self, arb_id: int, extended: bool) -> bool:
        if not self.filters:
            return True
        for can_id, mask, ext in self.filters:
            if (arb_id & mask) == (can_id & mask) and (ext is None or ext == extended):
                return True
        return False


class WebsocketHub:
    """The loop: accept, upgrade, answer events, forward CAN frames, run periodic tasks. :meth:`serve` until
    :meth:`stop`. ``clock`` is the monotonic clock of the periodic grids and the log's flush deadlines."""

    def __init__(self, host: str, port: int, channel_info: str, log: FrameSink | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.channel_info = channel_info
        self.log = log
        self.clock = clock
        self.listener = socket.create_server((host, port), reuse_port=False)
        self.listener.setblocking(False)
        # select(2), not epoll: its timeout has microsecond resolution (epoll's is whole milliseconds, rounded up),
        # which the periodic grids need; a handful of descriptors cost ~1.5 us more per wait than epoll
        self.sel = selectors.SelectSelector()
        self.sel.register(self.listener, selectors.EVENT_READ, None)
        self.clients: dict[int, _Client] = {}
        self.periodic = PeriodicTasks()
        self.frames = 0
        self.dropped_clients = 0
        self._ids = count(1)
        self._running = True

    def stop(self) -> None:
        self._running = False

    def serve(self, poll: float = 0.2) -> None:
        """Run until :meth:`stop`: each wait lasts at most ``poll`` [s], and ends by the next periodic grid point
        or log flush deadline; the sockets are served first, then the frames due, then the log."""
        select, periodic, log, clock = self.sel.select, self.periodic, self.log, self.clock
        while self._running:
            timeout = poll
            if periodic or (log is not None and log.deadline() is not None):
                now = clock()
                for due in (periodic.next_deadline(), log.deadline() if log is not None else None):
                    if due is not None:
                        timeout = min(timeout, max(0.0, due - now))
            for key, _ in select(timeout):
                if key.data is None:
                    self._accept()
                else:
                    self._readable(key.data)
            if periodic:
                for cid, frame in periodic.due(clock()):
                    src = self._by_id(cid)
                    if src is not None:
                        self._forward(src, frame)
            if log is not None:
                log.tick(clock())

    def close(self) -> None:
        for c in list(self.clients.values()):
            self._drop(c)
        with contextlib.suppress(Exception):
            self.sel.unregister(self.listener)
        self.listener.close()
        self.sel.close()

    # ------------------------------------------------------------------------------------------ connections
    def _accept(self) -> None:
        try:
            sock, addr = self.listener.accept()
        except BlockingIOError:
            return
        if sock.fileno() >= FD_LIMIT:
            sock.close()
            return
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        c = _Client(sock, f"{addr[0]}:{addr[1]}", next(self._ids))
        self.clients[sock.fileno()] = c
        self.sel.register(sock, selectors.EVENT_READ, c)

    def _by_id(self, cid: int) -> _Client | None:
        for c in self.clients.values():
            if c.cid == cid:
                return c
        return None

    def _drop(self, c: _Client) -> None:
        """Close ``c``; its periodic tasks end with it."""
        self.periodic.drop_owner(c.cid)
        self.clients.pop(c.sock.fileno(), None)
        with contextlib.suppress(Exception):
            self.sel.unregister(c.sock)
        with contextlib.suppress(Exception):
            c.sock.close()

    def _send(self, c: _Client, data: bytes) -> bool:
        try:
            c.sock.settimeout(SEND_TIMEOUT)
            c.sock.sendall(data)
            c.sock.setblocking(False)
            return True
        except OSError:
            self.dropped_clients += 1
            self._drop(c)
            return False

    def _readable(self, c: _Client) -> None:
        try:
            chunk = c.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(c)
            return
        c.rbuf += chunk
        if not c.upgraded:
            reply = wp.upgrade_reply(c.rbuf)
            if reply is None:
                return
            if reply is wp.BAD_REQUEST:
                self._send(c, reply)
                self._drop(c)
                return
            if not self._send(c, reply):
                return
            c.upgraded = True
        for opcode, data in wp.frames(c.rbuf):
            if not self._message(c, opcode, data):
                return

    # ------------------------------------------------------------------------------------------ messages
    def _message(self, c: _Client, opcode: int, data: bytes) -> bool:
        """Handle one websocket message; False once ``c`` is gone."""
        if opcode == wp.OP_BINARY:
            if c.joined and wp.is_can_message(data):
                self._forward(c, data)
            return c.sock.fileno() in self.clients
        if opcode == wp.OP_TEXT:
            self._event(c, data)
            return c.sock.fileno() in self.clients
        if opcode == wp.OP_PING:
            return self._send(c, wp.encode(wp.OP_PONG, data))
        if opcode == wp.OP_CLOSE:
            self._send(c, wp.encode(wp.OP_CLOSE, data[:2]))
            self._drop(c)
            return False
        return True

    def _event(self, c: _Client, data: bytes) -> None:
        try:
            event = json.loads(data)
            kind = event["type"]
            payload: Any = event.get("payload")
        except (ValueError, KeyError, TypeError, AttributeError):
            self._send(c, wp.event("error", "malformed event"))
            return
        try:
            if kind == "bus_request":
                self._join(c, (payload or {}).get("config") or {})
            elif not c.joined:
                self._send(c, wp.event("error", f"{kind} before bus_request"))
            elif kind == "message":
                self._forward(c, wp.message_from_json(payload))
            elif kind == "periodic_start":
                frame = wp.message_from_json(payload["msg"])
                period, duration = float(payload["period"]), payload.get("duration")
                self.periodic.start(c.cid, int(payload["msg"]["arbitration_id"]), frame, period,
                                    None if duration is None else float(duration), self.clock())
            elif kind == "periodic_stop":
                self.periodic.stop(c.cid, int(payload))
            else:
                self._send(c, wp.event("error", f"{kind} is not supported by this bus"))
        except (ValueError, KeyError, TypeError, AttributeError) as e:
            self._send(c, wp.event("error", f"malformed {kind}: {e}"))

    def _join(self, c: _Client, config: dict[str, Any]) -> None:
        filters = config.get("can_filters")
        if filters:
            c.filters = [(int(f["can_id"]), int(f["can_mask"]), f.get("extended")) for f in filters]
        c.echo = bool(config.get("receive_own_messages", False))
        c.joined = True
        self._send(c, wp.event("bus_response", {"channel_info": self.channel_info}))

    def _forward(self, src: _Client, data: bytes) -> None:
        """Stamp ``data`` (a binary CAN message) with the hub's time and write it to every recipient, ``src``
        included if it asked for its own messages, in client order; then log it."""
        now = time.time()
        stamped, arb_id, dlc, flags, body = wp.restamp(data, now)
        wire = wp.encode(wp.OP_BINARY, stamped)
        extended = bool(flags & wp.IS_EXTENDED_ID)
        self.frames += 1
        for c in list(self.clients.values()):
            if (c is not src or c.echo) and c.joined and c.accepts(arb_id, extended):
                self._send(c, wire)
        if self.log is not None:
            self.log(now, arb_id, dlc, flags, body)
