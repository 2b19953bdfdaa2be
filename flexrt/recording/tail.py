"""Following a run folder's files as their writers append to them: a stream's whole rows, a candump log's lines.

The real-time processes hand their rows to the kernel with one ``write`` of a slice (:mod:`flexrt.recording.stream`,
the hub's :mod:`flexrt.bus.framelog`), which neither blocks nor allocates; the recorder process
(:mod:`flexrt.recording.recorder`) follows those files with these tails and turns what they add into the run's MCAP.
So the page cache is the queue between them: a writer never waits for the recorder, and what a writer handed to the
kernel survives its SIGKILL and still reaches the recording.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.recording.stream import StreamError, parse_header

FRAME = np.dtype([("timestamp", "<f8"), ("arbitration_id", "<u4"), ("dlc", "u1"), ("flags", "u1"),
                  ("data", "u1", (8,))])
FRAME_DOCS = {"timestamp": "[s] the bus's receive stamp (Unix time)", "arbitration_id": "[-] CAN identifier",
              "dlc": "[-] data length", "flags": "[-] bits: 1 extended id, 2 remote frame, 4 error frame",
              "data": "[-] payload bytes (the first dlc are the frame's)"}
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR = 1, 2, 4
_READ = 1 << 22  # [bytes] read at most this much per poll: a long backlog is taken in steps


class _File:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd: int | None = None
        self.offset = 0

    def read(self) -> bytes:
        """What was appended since the last read ('' while the file does not exist)."""
        if self._fd is None:
            try:
                self._fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
            except FileNotFoundError:
                return b""
        data = os.pread(self._fd, _READ, self.offset)
        self.offset += len(data)
        return data

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class StreamTail:
    """The whole rows a stream file gained since the last :meth:`read` (its header parsed once it is whole)."""

    def __init__(self, path: str | Path) -> None:
        self.file = _File(Path(path))
        self.kind = ""
        self.meta: dict[str, Any] = {}
        self.dtype: np.dtype | None = None
        self._pending = b""

    def read(self) -> np.ndarray | None:
        """New rows (possibly none); None while the file has no whole header yet."""
        self._pending += self.file.read()
        if self.dtype is None:
            try:
                header, self.dtype, begin = parse_header(self._pending, self.file.path)
            except StreamError:
                return None  # not yet a whole header (or not a stream: nothing to follow)
            self.kind, self.meta = str(header.get("kind", "")), dict(header.get("meta") or {})
            self._pending = self._pending[begin:]
        n = len(self._pending) // self.dtype.itemsize
        rows = np.frombuffer(self._pending, self.dtype, count=n).copy()
        self._pending = self._pending[n * self.dtype.itemsize:]
        return rows

    def close(self) -> None:
        self.file.close()


class CandumpTail:
    """The frames a candump -L log (``(ts) iface id#data``) gained since the last :meth:`read`, as :data:`FRAME`."""

    def __init__(self, path: str | Path) -> None:
        self.file = _File(Path(path))
        self._pending = b""
        self.bad_lines = 0

    def read(self) -> np.ndarray:
        data = self._pending + self.file.read()
        end = data.rfind(b"\n") + 1
        self._pending = data[end:]
        frames = []
        for line in data[:end].split(b"\n")[:-1]:
            frame = parse_line(line)
            if frame is None:
                self.bad_lines += 1
            else:
                frames.append(frame)
        return np.array(frames, FRAME) if frames else np.zeros(0, FRAME)

    def close(self) -> None:
        self.file.close()


_NO_DATA = b"\0" * 8


def parse_line(line: bytes) -> tuple[float, int, int, int, bytes] | None:
    """One candump -L line as a :data:`FRAME` tuple; None if it is not one (CAN FD frames are not recorded here)."""
    try:
        stamp, _iface, frame = line.split()[:3]  # python-can adds a direction (" R" / " T") after the frame
        ident, _, body = frame.partition(b"#")
        flags = FLAG_EXTENDED if len(ident) == 8 else 0
        arb = int(ident, 16)
        if arb & 0x20000000:  # candump marks an error frame in the identifier
            flags |= FLAG_ERROR
            arb &= 0x1FFFFFFF
        if body.startswith(b"#"):
            return None  # CAN FD
        if body.startswith(b"R"):
            flags |= FLAG_REMOTE
            payload, dlc = b"", int(body[1:] or b"0", 16)
        else:
            payload = bytes.fromhex(body.decode())
            dlc = len(payload)
        if dlc > 8:
            return None
        return (float(stamp[1:-1]), arb, dlc, flags, np.frombuffer((payload + _NO_DATA)[:8], np.uint8))
    except (ValueError, IndexError):
        return None
