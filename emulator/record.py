"""Per-SYNC record of the emulated drive: preallocated numpy chunks, saved as one ``.npz``.

Fields (one row per SYNC received, in order):

    sync        int64    SYNC number since start-up (1-based)
    wall        float64  drive clock at the SYNC [s] (the ``now`` passed to the node)
    t           float64  plant time [s]; 0 at the brake release, NaN while the brake holds
    x           float64  (n, 4) true state after this SYNC's advance: q1 [rad], dq1 [rad/s], q2 [rad], dq2 [rad/s]
    tau         float64  motor torque applied from this SYNC on [N m]
    statusword  uint16   0x6041 as sent in TPDO1
    nmt         uint8    NMT state (heartbeat code: 0x7F pre-operational, 0x05 operational, 0x04 stopped)
    link_counts, motor_counts, motor_velocity  int32  drive.link_position, 0x6064 [counts], 0x606C [counts/s] sampled

Scalars saved alongside (``meta``): period [s], clock mode, node id and the drive's counters.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

_FIELDS: dict[str, tuple[Any, tuple[int, ...]]] = {
    "sync": (np.int64, ()),
    "wall": (np.float64, ()),
    "t": (np.float64, ()),
    "x": (np.float64, (4,)),
    "tau": (np.float64, ()),
    "statusword": (np.uint16, ()),
    "nmt": (np.uint8, ()),
    "link_counts": (np.int32, ()),
    "motor_counts": (np.int32, ()),
    "motor_velocity": (np.int32, ()),
}


class Recorder:
    """Rows appended in O(1) into chunks of ``chunk`` rows (a new chunk is allocated when one is full)."""

    def __init__(self, chunk: int = 65536) -> None:
        self.chunk = chunk
        self._chunks: list[dict[str, np.ndarray]] = []
        self._row = chunk  # forces the first allocation
        self.rows = 0

    def _grow(self) -> None:
        self._chunks.append({k: np.zeros((self.chunk, *shape), dtype) for k, (dtype, shape) in _FIELDS.items()})
        self._row = 0
        c = self._chunks[-1]
        self._sync, self._wall, self._t, self._x, self._tau = c["sync"], c["wall"], c["t"], c["x"], c["tau"]
        self._sw, self._nmt = c["statusword"], c["nmt"]
        self._link, self._motor, self._vel = c["link_counts"], c["motor_counts"], c["motor_velocity"]

    def append(self, sync: int, wall: float, t: float, x: tuple[float, float, float, float], tau: float,
               statusword: int, nmt: int, counts: tuple[int, int, int]) -> None:
        """One SYNC's row (units as in the module docstring)."""
        if self._row >= self.chunk:
            self._grow()
        i = self._row
        self._sync[i] = sync
        self._wall[i] = wall
        self._t[i] = t
        self._x[i] = x
        self._tau[i] = tau
        self._sw[i] = statusword
        self._nmt[i] = nmt
        self._link[i], self._motor[i], self._vel[i] = counts
        self._row = i + 1
        self.rows += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """All rows so far, one contiguous array per field."""
        out = {}
        for k, (dtype, shape) in _FIELDS.items():
            parts = [c[k] for c in self._chunks]
            if parts:
                parts[-1] = parts[-1][: self._row]
            out[k] = np.concatenate(parts) if parts else np.zeros((0, *shape), dtype)
        return out

    def save(self, path: str | Path, meta: dict[str, Any]) -> None:
        """Write the rows and ``meta`` scalars to exactly ``path`` (``.npz`` format, no suffix added)."""
        data = self.arrays()
        for k, v in meta.items():
            data[f"meta_{k}"] = np.asarray(v)
        with open(path, "wb") as f:
            np.savez(f, **data)
