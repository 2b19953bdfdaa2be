"""python-can-remote's wire format, server side: the websocket upgrade, websocket frames, CAN frame messages.

Pure functions on bytes, no sockets (the hub, :mod:`flexrt.bus.wshub`, does the I/O). The protocol is
``can.binary+json.v1`` as python-can-remote 0.3 speaks it: an HTTP upgrade, then websocket frames; events are
JSON text messages ``{"type": ..., "payload": ...}``; a CAN frame is the binary message
``0x01 | >dIBB (timestamp [s], arbitration id, dlc, flags) | data`` (``can_remote.protocol``).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator, Mapping
from typing import Any

from can_remote.protocol import (
    BINARY_MESSAGE_TYPE,
    BINARY_MSG_STRUCT,
    IS_BRS,
    IS_ERROR_FRAME,
    IS_ESI,
    IS_EXTENDED_ID,
    IS_FD,
    IS_REMOTE_FRAME,
)
from can_remote.websocket import get_accept_key

OP_TEXT, OP_BINARY, OP_CLOSE, OP_PING, OP_PONG = 0x1, 0x2, 0x8, 0x9, 0xA
SUBPROTOCOL = "can.binary+json.v1"
MAX_HEADER = 16384  # [bytes] an upgrade request longer than this is refused
HEAD_SIZE = 1 + BINARY_MSG_STRUCT.size  # type byte + (timestamp, id, dlc, flags)
BAD_REQUEST = b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n"
_HDR = struct.Struct(">H")
_LEN64 = struct.Struct(">Q")
_TYPE = bytes((BINARY_MESSAGE_TYPE,))
_FLAG_KEYS = (("is_extended_id", IS_EXTENDED_ID), ("is_remote_frame", IS_REMOTE_FRAME),
              ("is_error_frame", IS_ERROR_FRAME), ("is_fd", IS_FD), ("bitrate_switch", IS_BRS),
              ("error_state_indicator", IS_ESI))


def encode(opcode: int, payload: bytes) -> bytes:
    """An unmasked (server -> client) websocket frame, FIN set."""
    n = len(payload)
    if n <= 125:
        head = bytes((0x80 | opcode, n))
    elif n <= 0xFFFF:
        head = bytes((0x80 | opcode, 126)) + _HDR.pack(n)
    else:
        head = bytes((0x80 | opcode, 127)) + _LEN64.pack(n)
    return head + payload


def event(event_type: str, payload: Any) -> bytes:
    """A JSON event as a websocket text frame."""
    return encode(OP_TEXT, json.dumps({"type": event_type, "payload": payload}).encode())


def frames(buf: bytearray) -> Iterator[tuple[int, bytes]]:
    """(opcode, unmasked payload) of each complete websocket frame at the start of ``buf``, consumed from it.

    Stops at the first incomplete frame (the rest stays in ``buf`` for the next read). Fragmentation is not
    used by python-can-remote and is not reassembled.
    """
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
        if masked and n:
            key = bytes(buf[pos:pos + 4]) * (n // 4 + 1)
            data = (int.from_bytes(buf[pos + 4:need], "little") ^ int.from_bytes(key[:n], "little")).to_bytes(
                n, "little")
        else:
            data = bytes(buf[pos + (4 if masked else 0):need])
        del buf[:need]
        yield b1 & 0x0F, data


def upgrade_reply(buf: bytearray) -> bytes | None:
    """The answer to the HTTP upgrade request at the start of ``buf`` (consumed), or None while incomplete.

    ``101 Switching Protocols`` for a GET offering ``can.binary+json.v1``; :data:`BAD_REQUEST` otherwise
    (also for a request longer than :data:`MAX_HEADER`), after which the caller closes the connection.
    """
    end = buf.find(b"\r\n\r\n")
    if end < 0:
        return BAD_REQUEST if len(buf) > MAX_HEADER else None
    lines = bytes(buf[:end]).decode("latin-1").split("\r\n")
    del buf[: end + 4]
    headers = {}
    for line in lines[1:]:
        k, _, v = line.partition(":")
        headers[k.strip().lower()] = v.strip()
    key = headers.get("sec-websocket-key")
    offered = [p.strip() for p in headers.get("sec-websocket-protocol", "").split(",")]
    if not lines[0].startswith("GET ") or key is None or SUBPROTOCOL not in offered:
        return BAD_REQUEST
    return ("HTTP/1.1 101 Switching Protocols\r\nUpgrade: WebSocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Accept: {get_accept_key(key)}\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n"
            "\r\n").encode("latin-1")


def is_can_message(data: bytes) -> bool:
    """True for a binary CAN frame message (type byte 0x01 and a complete header)."""
    return len(data) >= HEAD_SIZE and data[0] == BINARY_MESSAGE_TYPE


def message_from_json(p: Mapping[str, Any]) -> bytes:
    """The binary CAN frame message (timestamp 0) of a JSON frame payload: the ``msg`` of ``periodic_start``, or
    the payload of a ``message`` event (python-can-remote's ``can.json.v1`` keys). Raises ValueError, TypeError or
    KeyError on a malformed one."""
    if not isinstance(p, Mapping):
        raise TypeError("frame payload is not an object")
    arb_id = int(p["arbitration_id"])
    body = bytes(p.get("data") or [])
    dlc = int(p.get("dlc", len(body)))
    if not (0 <= arb_id <= 0x1FFFFFFF and 0 <= dlc <= 64 and len(body) <= 64):
        raise ValueError("arbitration id, dlc or data out of range")
    flags = 0
    for key, bit in _FLAG_KEYS:
        if p.get(key):
            flags |= bit
    return _TYPE + BINARY_MSG_STRUCT.pack(0.0, arb_id, dlc, flags) + body


def restamp(data: bytes, timestamp: float) -> tuple[bytes, int, int, int, bytes]:
    """(binary message stamped ``timestamp`` [s], arbitration id, dlc, flags, data) of a binary CAN message."""
    _, arb_id, dlc, flags = BINARY_MSG_STRUCT.unpack_from(data, 1)
    body = data[HEAD_SIZE:]
    return _TYPE + BINARY_MSG_STRUCT.pack(timestamp, arb_id, dlc, flags) + body, arb_id, dlc, flags, body
