"""The emulated drive's flight recorder: one row per SYNC and per drive event, kept in memory and streamed to disk.

Rows are :data:`flexrt.recording.plant.ROW` (fields and units there): a SYNC row each time a SYNC is handled
(:meth:`Recorder.on_sync`, the plant truth as before) and an event row whenever, between SYNCs, what the drive does
changed (:meth:`Recorder.on_tick`: the torque it applies, its CiA 402 or NMT state, an EMCY sent). So the record
shows the drive's own reactions, e.g. the quick stop ramp of its SYNC watchdog after the master went silent.

Rows go into preallocated chunks (O(1) per row, a new chunk when one is full). With :meth:`Recorder.stream_to` the
rows are also appended to a stream file (:mod:`flexrt.recording.stream`) at most every :data:`FLUSH_INTERVAL` of
drive time, after the SYNC's TPDOs went out; :meth:`Recorder.save` writes the finished ``.npz``
(:func:`flexrt.recording.plant.npz_arrays` plus ``meta_*`` scalars). A stream that fails to write stops streaming
(``stream_error`` says why); the drive never stops for its recorder.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from emulator import od
from flexrt.recording import plant
from flexrt.recording.stream import StreamWriter

if TYPE_CHECKING:
    from emulator.drive import DriveNode

FLUSH_INTERVAL = 0.05  # [s] of drive time between stream flushes (the issue allows 100 ms of loss)


class Recorder:
    """Rows of one drive node in chunks of ``chunk`` rows; see the module docstring."""

    def __init__(self, chunk: int = 65536) -> None:
        self.chunk = chunk
        self._chunks: list[np.ndarray] = []
        self._row = chunk  # forces the first allocation
        self.rows = 0
        self.stream: StreamWriter | None = None
        self.stream_error: str | None = None
        self._flushed = 0  # rows already in the stream
        self._next_flush = math.inf
        self._last: tuple[Any, ...] = ()

    # ------------------------------------------------------------------ rows

    def on_sync(self, node: DriveNode, now: float, counts: tuple[int, int, int]) -> None:
        """The row of the SYNC just handled at drive time ``now`` [s] (encoders sampled as ``counts``)."""
        self._append(plant.KIND_SYNC, node, now, counts)
        if now >= self._next_flush:
            self.flush(now)

    def on_tick(self, node: DriveNode, now: float) -> None:
        """Between SYNCs: an event row if the drive's torque, states or EMCY count changed since the last row."""
        if self._state(node) != self._last:
            pv = node.pv
            self._append(plant.KIND_EVENT, node, now,
                         (pv[node.link_key], pv[od.K_POSITION], pv[od.K_VELOCITY]))
        if now >= self._next_flush:
            self.flush(now)

    @staticmethod
    def _state(node: DriveNode) -> tuple[Any, ...]:
        return (node.torque.applied, node.sm.state, node.nmt.state, node.pv[od.K_STATUSWORD], node.counters.emcys)

    def _append(self, kind: int, node: DriveNode, now: float, counts: tuple[int, int, int]) -> None:
        if self._row >= self.chunk:
            self._grow()
        axis, pv = node.axis, node.pv
        # one tuple in plant.ROW's field order: a whole-row store is several times cheaper than field by field
        self._chunks[-1][self._row] = (
            kind, node.counters.syncs, now, axis.t if axis.released else math.nan, axis.x[:4], axis.modes(),
            node.torque.applied, node.scaling.torque_si(node.device.target_raw), pv[od.K_STATUSWORD],
            node.nmt.state.value, plant.STATE_INDEX[node.sm.state], pv[od.K_ERROR_CODE], pv[od.K_ERROR_REGISTER],
            node.counters.emcys, *counts)
        self._row += 1
        self.rows += 1
        self._last = self._state(node)

    def _grow(self) -> None:
        self._chunks.append(np.zeros(self.chunk, plant.ROW))
        self._row = 0

    def all_rows(self) -> np.ndarray:
        """Every row so far (SYNC and event rows, in order), one contiguous array of
        :data:`~flexrt.recording.plant.ROW`."""
        if not self._chunks:
            return np.zeros(0, plant.ROW)
        return np.concatenate([*self._chunks[:-1], self._chunks[-1][: self._row]])

    def arrays(self) -> dict[str, np.ndarray]:
        """The SYNC rows so far, one contiguous array per field of :data:`~flexrt.recording.plant.SYNC_KEYS`."""
        rows = self.all_rows()
        sync = rows[rows["kind"] == plant.KIND_SYNC]
        return {k: np.ascontiguousarray(sync[k]) for k in plant.SYNC_KEYS}

    # ------------------------------------------------------------------ files

    def stream_to(self, path: str | Path, meta: dict[str, Any]) -> None:
        """Stream the rows to ``path`` from now on (rows recorded so far first); ``OSError`` if it cannot open."""
        head = {**meta, "flush_interval": FLUSH_INTERVAL, "opened_monotonic": time.monotonic(),
                "opened_unix": time.time()}
        self.stream = StreamWriter(path, plant.ROW, plant.STREAM_KIND, head)
        self._flushed = 0
        self._next_flush = -math.inf

    def flush(self, now: float | None = None) -> None:
        """Append the rows not yet in the stream; the next flush is due :data:`FLUSH_INTERVAL` after ``now``."""
        stream = self.stream
        if stream is None:
            return
        self._next_flush = math.inf if now is None else now + FLUSH_INTERVAL
        try:
            while self._flushed < self.rows:
                c, i = divmod(self._flushed, self.chunk)
                end = self._row if c == len(self._chunks) - 1 else self.chunk
                stream.write(self._chunks[c][i:end])
                self._flushed += end - i
        except OSError as e:
            self.stream_error = f"{stream.path}: {e.strerror or e}"
            self.stream = None
            self._next_flush = math.inf
            stream.close()

    def close_stream(self) -> None:
        """Last flush and close (the stream file stays: the run folder's tape of the run)."""
        self.flush()
        if self.stream is not None:
            self.stream.close()
            self.stream = None

    def save(self, path: str | Path, meta: dict[str, Any]) -> None:
        """Close the stream, then write the rows and ``meta`` scalars to exactly ``path`` (``.npz`` format)."""
        self.close_stream()
        data = plant.npz_arrays(self.all_rows())
        for k, v in meta.items():
            data[f"meta_{k}"] = np.asarray(v)
        with open(path, "wb") as f:
            np.savez(f, **data)


def stream_path(npz: str | Path) -> Path:
    """Where the stream of the record ``npz`` goes: beside it, suffix ``.stream`` (plant.npz -> plant.stream)."""
    return Path(npz).with_suffix(".stream")
