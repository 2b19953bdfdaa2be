"""The hub's bus log as a flight recorder: append-only, on disk within :data:`FLUSH_INTERVAL` of each frame.

:class:`FrameLog` writes every frame through a python-can writer chosen by the file's suffix (as ``can.Logger``
does). For ``.log`` (candump -L, the bench's ``bus.log``) the writer's lines are batched in memory and handed to
the kernel in whole lines by one ``write`` on an ``O_APPEND`` descriptor, so what a SIGKILL of the hub leaves is a
complete log up to the last flush, readable by ``can.LogReader`` and can-utils. Other suffixes get the writer's
own file flushed on the same schedule: text formats lose at most a torn last line, binary containers (BLF, MF4)
keep their own internal buffering and are finished only by a clean stop. The hub calls :meth:`FrameLog.tick`
from its loop and sleeps no longer than :meth:`FrameLog.deadline`, so the flush happens while frames flow and
on idle alike.
"""

from __future__ import annotations

import io
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from can_remote.protocol import IS_BRS, IS_ERROR_FRAME, IS_ESI, IS_EXTENDED_ID, IS_FD, IS_REMOTE_FRAME

FLUSH_INTERVAL = 0.05  # [s] longest a written frame stays in the process before it reaches the kernel


class _AppendLines(io.TextIOBase):
    """A text sink batching writes in memory; :meth:`flush` appends them to the file with one ``os.write``."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self._parts: list[str] = []
        self._size = 0

    def write(self, s: str) -> int:  # type: ignore[override]
        self._parts.append(s)
        return len(s)

    def flush(self) -> None:
        if self._parts and self._fd >= 0:
            data = "".join(self._parts).encode()
            self._parts.clear()
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
            self._size += len(data)

    def tell(self) -> int:
        return self._size

    def close(self) -> None:
        if self._fd >= 0:
            self.flush()
            os.close(self._fd)
            self._fd = -1
        super().close()


class FrameLog:
    """Every forwarded frame into ``path`` (format from the suffix); callable as the hub's ``on_frame``.

    Contract: a frame written at monotonic time t has reached the kernel (page cache: survives a SIGKILL of this
    process, not a power cut) once the hub's loop has run :meth:`tick` at or after t + :data:`FLUSH_INTERVAL`.
    """

    def __init__(self, path: str | Path, clock: Callable[[], float] = time.monotonic) -> None:
        import can

        self._can = can
        self._clock = clock
        self._due: float | None = None
        if Path(path).suffix.lower() == ".log":
            self._sink: Any = _AppendLines(Path(path))
            self._writer: Any = can.CanutilsLogWriter(self._sink)
        else:
            self._writer = can.Logger(str(path))
            self._sink = getattr(self._writer, "file", None)

    def __call__(self, ts: float, arb_id: int, dlc: int, flags: int, body: bytes) -> None:
        self.message(self._can.Message(
            timestamp=ts, arbitration_id=arb_id, dlc=dlc, data=body, is_extended_id=bool(flags & IS_EXTENDED_ID),
            is_remote_frame=bool(flags & IS_REMOTE_FRAME), is_error_frame=bool(flags & IS_ERROR_FRAME),
            is_fd=bool(flags & IS_FD), bitrate_switch=bool(flags & IS_BRS),
            error_state_indicator=bool(flags & IS_ESI), check=False))

    def message(self, msg: Any) -> None:
        """Log a ``can.Message`` (stamped already)."""
        self._writer.on_message_received(msg)
        if self._due is None:
            self._due = self._clock() + FLUSH_INTERVAL

    def deadline(self) -> float | None:
        """Monotonic time [s] by which the next flush is due; None when everything written is flushed."""
        return self._due

    def tick(self, now: float) -> None:
        """Flush if due at ``now``."""
        if self._due is not None and now >= self._due:
            self.flush()

    def flush(self) -> None:
        self._due = None
        if self._sink is not None and hasattr(self._sink, "flush"):
            self._sink.flush()

    def close(self) -> None:
        """Flush and close the file (the writer's ``stop``)."""
        self._due = None
        self._writer.stop()
