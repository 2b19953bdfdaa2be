"""A stream of fixed-size binary rows on disk: append-only, readable whatever happened to its writer.

Layout of a stream file::

    b"FLXRTSTR"        8 bytes, the magic
    L                  uint32, little-endian: length of the header text that follows
    header             L bytes of UTF-8 JSON (space-padded so that the rows start at a multiple of 16 bytes):
                       {"version": 1, "kind": ..., "fields": [[name, format, shape], ...], "itemsize": n,
                        "meta": {...}}
    rows               whole rows of the numpy structured dtype the fields describe, in the order written

Contract of :class:`StreamWriter`: the header is written by one ``os.write`` when the file is opened; every
:meth:`StreamWriter.write` appends whole rows (``O_APPEND``, a short write continued until all bytes are out), so
the file is always the header plus rows, except that a writer killed inside a write can leave a torn last row.
Written rows are in the kernel's page cache at once: they survive the writer's death (SIGKILL included), not a
crash of the machine (no ``fsync`` per write; :meth:`StreamWriter.close` does one).

:func:`read_stream` returns the rows and ignores a torn last row (its byte count is reported), so a stream read
after a SIGKILL holds every row written before it.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.errors import FlexrtError

MAGIC = b"FLXRTSTR"
VERSION = 1
_LENGTH = struct.Struct("<I")
_ALIGN = 16  # rows start at a multiple of this many bytes
MAX_HEADER = 1 << 20  # [bytes] a longer header is not a stream of ours


class StreamError(FlexrtError):
    """A file is not a readable stream (wrong magic, cut inside its header, unknown version or fields)."""

    exit_code = 2


def fields_of(dtype: np.dtype) -> list[list[Any]]:
    """The JSON form of a flat structured ``dtype``: ``[name, format, shape]`` per field (packed, no padding)."""
    if dtype.names is None:
        raise ValueError("a stream row must be a structured dtype")
    out: list[list[Any]] = []
    offset = 0
    for name in dtype.names:
        sub, field_offset = dtype.fields[name][:2]  # type: ignore[index]
        if field_offset != offset:
            raise ValueError(f"stream row field {name!r}: rows must be packed (no padding, no overlap)")
        base, shape = (sub.base, sub.shape) if sub.shape else (sub, ())
        if base.names is not None or base.hasobject:
            raise ValueError(f"stream row field {name!r}: only plain numeric fields")
        out.append([name, base.str, list(shape)])
        offset += sub.itemsize
    return out


def dtype_of(fields: list[list[Any]]) -> np.dtype:
    """The structured dtype of a header's ``fields`` (inverse of :func:`fields_of`)."""
    try:
        return np.dtype([(str(name), str(fmt), tuple(int(n) for n in shape)) for name, fmt, shape in fields])
    except (TypeError, ValueError) as e:
        raise StreamError(f"stream header: bad fields ({e})") from e


def header_bytes(kind: str, dtype: np.dtype, meta: dict[str, Any]) -> bytes:
    """Magic, length and the JSON header of a stream of ``dtype`` rows, padded to the row alignment."""
    text = json.dumps({"version": VERSION, "kind": kind, "fields": fields_of(dtype), "itemsize": dtype.itemsize,
                       "meta": meta}, default=str, allow_nan=True).encode()
    start = len(MAGIC) + _LENGTH.size
    pad = -(start + len(text)) % _ALIGN
    text += b" " * pad
    return MAGIC + _LENGTH.pack(len(text)) + text


class StreamWriter:
    """Appends whole rows of ``dtype`` to a new file ``path`` (replaced if it exists); see the module docstring.

    ``kind`` names what the rows are (``"records"``, ``"plant"``); ``meta`` (JSON-able) goes into the header.
    ``OSError`` from opening or writing propagates: the caller decides whether the recording may stop.
    """

    def __init__(self, path: str | Path, dtype: np.dtype, kind: str, meta: dict[str, Any]) -> None:
        self.path = Path(path)
        self.dtype = np.dtype(dtype)
        self.rows = 0
        head = header_bytes(kind, self.dtype, meta)
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND | getattr(os, "O_CLOEXEC", 0)
        self._fd: int | None = os.open(self.path, flags, 0o644)
        try:
            self._write_all(memoryview(head))
        except BaseException:
            self.close()
            raise

    @property
    def closed(self) -> bool:
        return self._fd is None

    def write(self, rows: np.ndarray) -> None:
        """Append ``rows`` (a C-contiguous 1-D array of the stream's dtype, e.g. a slice of a preallocated one)."""
        if rows.dtype != self.dtype:
            raise ValueError(f"rows of dtype {rows.dtype} on a stream of {self.dtype}")
        if len(rows):
            self._write_all(memoryview(rows.view(np.uint8)))
            self.rows += len(rows)

    def _write_all(self, data: memoryview) -> None:
        if self._fd is None:
            raise ValueError(f"stream {self.path} is closed")
        while len(data):
            data = data[os.write(self._fd, data):]

    def __enter__(self) -> StreamWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Flush to the device (``fsync``, best effort) and close; idempotent."""
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                os.fsync(fd)
            except OSError:
                pass
            finally:
                os.close(fd)


@dataclass
class Stream:
    """A stream as read: ``kind``, header ``meta``, ``rows`` (read-only structured array), ``torn_bytes`` of a torn
    last row that was ignored (0 if the file ended on a whole row)."""

    path: Path
    kind: str
    meta: dict[str, Any]
    rows: np.ndarray
    torn_bytes: int


def parse_header(data: bytes, path: str | Path) -> tuple[dict[str, Any], np.dtype, int]:
    """The header of a stream whose first bytes are ``data``: (header, row dtype, offset of the first row).
    ``StreamError`` if ``data`` is not (or not yet, for a file being opened) a whole header."""
    start = len(MAGIC) + _LENGTH.size
    if len(data) < start or data[: len(MAGIC)] != MAGIC:
        raise StreamError(f"{path}: not a flexrt stream (no header)")
    (length,) = _LENGTH.unpack_from(data, len(MAGIC))
    if length > MAX_HEADER or start + length > len(data):
        raise StreamError(f"{path}: not a flexrt stream (header cut or too long)")
    try:
        header = json.loads(data[start: start + length].decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise StreamError(f"{path}: stream header is not JSON ({e})") from e
    if not isinstance(header, dict) or header.get("version") != VERSION:
        raise StreamError(f"{path}: unknown stream version {header.get('version') if isinstance(header, dict) else ''}")
    dtype = dtype_of(header.get("fields", []))
    if dtype.itemsize != header.get("itemsize"):
        raise StreamError(f"{path}: stream header itemsize {header.get('itemsize')} != {dtype.itemsize} of its fields")
    return header, dtype, start + length


def read_stream(path: str | Path) -> Stream:
    """Read a stream file; a torn last row is ignored. ``StreamError`` (one line) if it is not a readable stream."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise StreamError(f"{path}: cannot read ({e.strerror or e})") from e
    header, dtype, begin = parse_header(data, path)
    n, torn = divmod(len(data) - begin, dtype.itemsize)
    rows = np.frombuffer(data, dtype, count=n, offset=begin)
    return Stream(path, str(header.get("kind", "")), dict(header.get("meta") or {}), rows, torn)
