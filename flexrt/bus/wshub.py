"""A single-threaded hub speaking python-can-remote's websocket protocol: the loopback CAN bus of the bench.

Clients are python-can-remote's own ``RemoteBus`` (``can.Bus(interface="remote", channel="ws://127.0.0.1:P/")``),
unchanged. The hub waits on all client sockets with one ``selectors`` loop and writes each frame straight to the
other clients' sockets, in the order received, with the server-side ``can_filters`` of each client's bus request
applied, and optionally appends it to a ``can.Logger`` (candump -L format). Unlike the stock server (two threads
per client, see docs/design.md "On the bus") no frame crosses a thread.

Protocol (``can.binary+json.v1``, as python-can-remote 0.3): HTTP upgrade, then websocket frames; the client
sends ``{"type": "bus_request", "payload": {"config": {...}}}`` (text), the hub answers ``bus_response``; CAN
frames are binary messages ``0x01 | >dIBB (timestamp, id, dlc, flags) | data``. Periodic tasks are refused (the
project never uses them). The hub stamps each frame with its own receive time, as a virtual bus does.
"""

from __future__ import annotations

import contextlib
import json
import selectors
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from can_remote.protocol import (
    BINARY_MESSAGE_TYPE,
    BINARY_MSG_STRUCT,
    IS_ERROR_FRAME,
    IS_EXTENDED_ID,
    IS_FD,
    IS_REMOTE_FRAME,
)
from can_remote.websocket import get_accept_key

OP_TEXT, OP_BINARY, OP_CLOSE, OP_PING, OP_PONG = 0x1, 0x2, 0x8, 0x9, 0xA
SEND_TIMEOUT = 0.5  # [s] a client that does not drain its socket for this long is dropped
_HDR = struct.Struct(">H")
_LEN64 = struct.Struct(">Q")


def _frame(opcode: int, payload: bytes) -> bytes:
    """An unmasked (server -> client) websocket frame."""
    n = len(payload)
    if n <= 125:
        head = bytes((0x80 | opcode, n))
    elif n <= 0xFFFF:
        head = bytes((0x80 | opcode, 126)) + _HDR.pack(n)
    else:
        head = bytes((0x80 | opcode, 127)) + _LEN64.pack(n)
    return head + payload


def _text(event_type: str, payload: Any) -> bytes:
    return _frame(OP_TEXT, json.dumps({"type": event_type, "payload": payload}).encode())


@dataclass
class _Client:
    sock: socket.socket
    addr: str
    rbuf: bytearray = field(default_factory=bytearray)
    upgraded: bool = False
    joined: bool = False  # bus request answered
    filters: list[tuple[int, int, bool | None]] | None = None

    def accepts(self, arb_id: int, extended: bool) -> bool:
        if not self.filters:
            return True
        for can_id, mask, ext in self.filters:
            if (arb_id & mask) == (can_id & mask) and (ext is None or ext == extended):
                return True
        return False


class WebsocketHub:
    """The loop: accept, upgrade, answer bus requests, forward CAN frames. :meth:`serve` until :meth:`stop`."""

    def __init__(self, host: str, port: int, channel_info: str,
                 on_frame: Callable[[float, int, int, int, bytes], None] | None = None) -> None:
        self.channel_info = channel_info
        self.on_frame = on_frame
        self.listener = socket.create_server((host, port), reuse_port=False)
        self.listener.setblocking(False)
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.listener, selectors.EVENT_READ, None)
        self.clients: dict[int, _Client] = {}
        self.frames = 0
        self.dropped_clients = 0
        self._running = True

    def stop(self) -> None:
        self._running = False

    def serve(self, poll: float = 0.2) -> None:
        select = self.sel.select
        while self._running:
            for key, _ in select(poll):
                if key.data is None:
                    self._accept()
                else:
                    self._readable(key.data)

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
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        c = _Client(sock, f"{addr[0]}:{addr[1]}")
        self.clients[sock.fileno()] = c
        self.sel.register(sock, selectors.EVENT_READ, c)

    def _drop(self, c: _Client) -> None:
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
            self._upgrade(c)
            if not c.upgraded:
                return
        self._parse(c)

    def _upgrade(self, c: _Client) -> None:
        end = c.rbuf.find(b"\r\n\r\n")
        if end < 0:
            if len(c.rbuf) > 16384:
                self._drop(c)
            return
        head = bytes(c.rbuf[:end]).decode("latin-1").split("\r\n")
        del c.rbuf[: end + 4]
        headers = {}
        for line in head[1:]:
            k, _, v = line.partition(":")
            headers[k.strip().lower()] = v.strip()
        key = headers.get("sec-websocket-key")
        if not head or not head[0].startswith("GET ") or key is None:
            self._send(c, b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
            self._drop(c)
            return
        offered = [p.strip() for p in headers.get("sec-websocket-protocol", "").split(",")]
        if "can.binary+json.v1" not in offered:
            self._send(c, b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
            self._drop(c)
            return
        reply = ("HTTP/1.1 101 Switching Protocols\r\nUpgrade: WebSocket\r\nConnection: Upgrade\r\n"
                 f"Sec-WebSocket-Accept: {get_accept_key(key)}\r\nSec-WebSocket-Protocol: can.binary+json.v1\r\n"
                 "\r\n")
        if self._send(c, reply.encode("latin-1")):
            c.upgraded = True

    # ------------------------------------------------------------------------------------------ frames
    def _parse(self, c: _Client) -> None:
        buf = c.rbuf
        while len(buf) >= 2:
            b1, b2 = buf[0], buf[1]
            n = b2 & 0x7F
            pos = 2
            if n == 126:
                if len(buf) < 4:
                    return
                n = _HDR.unpack_from(buf, 2)[0]
                pos = 4
            elif n == 127:
                if len(buf) < 10:
                    return
                n = _LEN64.unpack_from(buf, 2)[0]
                pos = 10
            masked = b2 & 0x80
            need = pos + (4 if masked else 0) + n
            if len(buf) < need:
                return
            if masked:
                mask = buf[pos:pos + 4]
                data = bytes(b ^ mask[i & 3] for i, b in enumerate(buf[pos + 4:need]))
            else:
                data = bytes(buf[pos:need])
            del buf[:need]
            if not self._message(c, b1 & 0x0F, data):
                return

    def _message(self, c: _Client, opcode: int, data: bytes) -> bool:
        if opcode == OP_BINARY:
            if c.joined and data and data[0] == BINARY_MESSAGE_TYPE and len(data) >= 1 + BINARY_MSG_STRUCT.size:
                self._forward(c, data)
            return True
        if opcode == OP_TEXT:
            self._event(c, data)
            return c.sock.fileno() in self.clients
        if opcode == OP_PING:
            return self._send(c, _frame(OP_PONG, data))
        if opcode == OP_CLOSE:
            self._send(c, _frame(OP_CLOSE, data[:2]))
            self._drop(c)
            return False
        return True

    def _event(self, c: _Client, data: bytes) -> None:
        try:
            event = json.loads(data)
            kind = event["type"]
        except (ValueError, KeyError, TypeError):
            self._send(c, _text("error", "malformed event"))
            return
        if kind == "bus_request":
            config = event.get("payload", {}).get("config", {}) or {}
            filters = config.get("can_filters")
            if filters:
                c.filters = [(int(f["can_id"]), int(f["can_mask"]), f.get("extended")) for f in filters]
            c.joined = True
            self._send(c, _text("bus_response", {"channel_info": self.channel_info}))
        elif kind == "message":  # json-encoded frame (can.json.v1 style payload)
            p = event.get("payload", {})
            flags = (IS_EXTENDED_ID if p.get("is_extended_id") else 0) | (
                IS_REMOTE_FRAME if p.get("is_remote_frame") else 0) | (IS_ERROR_FRAME if p.get("is_error_frame") else 0)
            body = bytes(p.get("data", []))
            self._forward(c, bytes((BINARY_MESSAGE_TYPE,)) + BINARY_MSG_STRUCT.pack(
                0.0, int(p.get("arbitration_id", 0)), int(p.get("dlc", len(body))), flags) + body)
        else:
            self._send(c, _text("error", f"{kind} is not supported by this bus"))

    def _forward(self, src: _Client, data: bytes) -> None:
        now = time.time()
        _, arb_id, dlc, flags = BINARY_MSG_STRUCT.unpack_from(data, 1)
        body = data[1 + BINARY_MSG_STRUCT.size:]
        stamped = bytes((BINARY_MESSAGE_TYPE,)) + BINARY_MSG_STRUCT.pack(now, arb_id, dlc, flags) + body
        wire = _frame(OP_BINARY, stamped)
        extended = bool(flags & IS_EXTENDED_ID)
        self.frames += 1
        for c in list(self.clients.values()):
            if c is not src and c.joined and c.accepts(arb_id, extended):
                self._send(c, wire)
        if self.on_frame is not None:
            self.on_frame(now, arb_id, dlc, flags, body)


def frame_logger(path: str) -> tuple[Callable[[float, int, int, int, bytes], None], Callable[[], None]]:
    """(on_frame, close) writing every frame through python-can's ``can.Logger`` (format from the suffix)."""
    import can

    writer = can.Logger(path)

    def on_frame(ts: float, arb_id: int, dlc: int, flags: int, body: bytes) -> None:
        writer.on_message_received(can.Message(
            timestamp=ts, arbitration_id=arb_id, dlc=dlc, data=body, is_extended_id=bool(flags & IS_EXTENDED_ID),
            is_remote_frame=bool(flags & IS_REMOTE_FRAME), is_error_frame=bool(flags & IS_ERROR_FRAME),
            is_fd=bool(flags & IS_FD), check=False))

    return on_frame, writer.stop
