"""Rows of a numpy structured dtype as ROS 2 messages: a ``ros2msg`` schema naming each field and its unit, CDR bytes.

MCAP files and Foxglove's WebSocket protocol carry messages in a self-describing encoding; ROS 2's (schema
encoding ``ros2msg``, message encoding ``cdr``) is the one ROS 2, Foxglove and PlotJuggler all decode, and it maps
onto a flat numpy row with no per-message work: a message is the 4-byte encapsulation header (little-endian plain
CDR) and the row's fields, each aligned to its size, fixed-size arrays inline. :func:`encode` turns a block of rows
into messages with one vectorised copy; :func:`decode` is its inverse (the run folder's tooling reads a file back
with it; third-party readers use the schema).

The schema text is a ROS 2 ``.msg``: one line per field, ``float64 y  # [rad] link angle``, so the unit and meaning
of every field travel in the file.
"""

from __future__ import annotations

from typing import Any

import numpy as np

HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0
_TYPES = {"f8": "float64", "f4": "float32", "i8": "int64", "i4": "int32", "i2": "int16", "i1": "int8",
          "u8": "uint64", "u4": "uint32", "u2": "uint16", "u1": "uint8", "b1": "bool"}


def _base(dtype: np.dtype, name: str) -> tuple[np.dtype, tuple[int, ...]]:
    sub = dtype.fields[name][0]  # type: ignore[index]
    return (sub.base, sub.shape) if sub.shape else (sub, ())


def aligned(dtype: np.dtype) -> np.dtype:
    """``dtype`` laid out as CDR lays a message out: each field at a multiple of its element size, no tail."""
    names, formats, offsets = [], [], []
    off = 0
    for name in dtype.names or ():
        base, shape = _base(dtype, name)
        size = base.itemsize
        off += -off % size
        names.append(name)
        formats.append((base.newbyteorder("<"), shape) if shape else base.newbyteorder("<"))
        offsets.append(off)
        off += size * int(np.prod(shape, dtype=int))
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": off})


def schema(dtype: np.dtype, docs: dict[str, str]) -> str:
    """The ``.msg`` text of rows of ``dtype``; ``docs[field]`` (``"[unit] meaning"``) becomes its comment."""
    lines = []
    for name in dtype.names or ():
        base, shape = _base(dtype, name)
        kind = _TYPES.get(f"{base.kind}{base.itemsize}")
        if kind is None:
            raise ValueError(f"field {name!r}: no ROS 2 type for {base}")
        arr = "".join(f"[{n}]" for n in shape)
        doc = docs.get(name)
        lines.append(f"{kind}{arr} {name}" + (f"  # {doc}" if doc else ""))
    return "\n".join(lines) + "\n"


def encode(rows: np.ndarray) -> list[bytes]:
    """One CDR message per row of ``rows`` (a structured array)."""
    layout = aligned(rows.dtype)
    out = np.zeros(len(rows), layout)
    for name in rows.dtype.names or ():
        out[name] = rows[name]
    buf = out.tobytes()
    size = layout.itemsize
    return [HEADER + buf[i: i + size] for i in range(0, len(buf), size)]


def decode(messages: list[bytes], dtype: np.dtype) -> np.ndarray:
    """Rows of ``dtype`` from messages :func:`encode` made for it."""
    layout = aligned(dtype)
    size = layout.itemsize
    body = b"".join(m[len(HEADER): len(HEADER) + size] for m in messages)
    if len(body) != size * len(messages):
        raise ValueError(f"a message is shorter than the {size} B of its row")
    wire = np.frombuffer(body, layout, count=len(messages))
    out = np.zeros(len(messages), dtype)
    for name in dtype.names or ():
        out[name] = wire[name]
    return out


def fields_json(dtype: np.dtype) -> list[list[Any]]:
    """``[name, format, shape]`` per field: the numpy form of a channel's rows, kept in its metadata."""
    out = []
    for name in dtype.names or ():
        base, shape = _base(dtype, name)
        out.append([name, base.str, list(shape)])
    return out


def dtype_from(fields: list[list[Any]]) -> np.dtype:
    return np.dtype([(str(n), str(f), tuple(int(s) for s in shape)) for n, f, shape in fields])
