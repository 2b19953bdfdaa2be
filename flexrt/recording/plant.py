"""The emulated drive's row: what the drive did and the true plant behind it, one row per SYNC or drive event.

Written by the emulator (:mod:`emulator.record`) to ``plant.stream`` as the run goes, and to ``plant.npz`` at its
end; read back by the run-folder tooling (:mod:`flexrt.app.bench.recover`). Fields (SI units):

==================== ======= ===========================================================================
field                type    meaning
==================== ======= ===========================================================================
kind                 uint8   :data:`KIND_SYNC` (a SYNC was handled) or :data:`KIND_EVENT` (between SYNCs, the
                             drive's torque, state, NMT state or EMCY count changed: its watchdog's quick stop
                             ramp, a fault reaction, an NMT command, ...)
sync                 int64   SYNCs received so far (1-based at the first SYNC row)
wall                 float64 drive clock [s] (``time.monotonic`` in the emulator process; at a SYNC its receive
                             stamp moved onto that clock)
t                    float64 plant time [s]; 0 at the brake release, NaN while the brake holds
x                    float64 (4,) true state: q1 [rad], dq1 [rad/s], q2 [rad], dq2 [rad/s]
modes                float64 (4,) the true plant's unmodelled modes' states after x (``plant.drive_train``'s
                             gearbox angle and rate, then ``plant.link_mode``'s tip angle and rate; NaN where
                             there is no mode): x and this are the whole state of :class:`flexrt.model.plant.Plant`
tau                  float64 motor torque the drive applies from this row on [N m]
target_tau           float64 target torque 0x6071 last received [N m]
statusword           uint16  0x6041 as the next TPDO1 sends it
nmt                  uint8   NMT state (heartbeat code: 0x7F pre-operational, 0x05 operational, 0x04 stopped)
state                uint8   CiA 402 state: index into :data:`STATES`
error_code           uint16  0x603F (the last EMCY code; 0 after a reset)
error_register       uint8   0x1001
emcys                uint32  EMCY frames sent so far (an increase marks the row of an EMCY)
link_counts          int32   drive.link_position [counts] as last sampled
motor_counts         int32   0x6064 [counts] as last sampled
motor_velocity       int32   0x606C [counts/s] as last sampled
==================== ======= ===========================================================================

``plant.npz`` keeps its per-SYNC arrays (:data:`SYNC_KEYS`, rows of kind SYNC, as before the flight recorder), the
per-SYNC ``modes`` (a stream written before that field has none), and adds the drive's whole timeline, every row
of either kind, as ``drive_<field>`` (:data:`TIMELINE_FIELDS`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexrt.protocol import cia402

STREAM_KIND = "plant"
KIND_SYNC = 1
KIND_EVENT = 2
STATES: tuple[cia402.DriveState, ...] = tuple(cia402.DriveState)
STATE_INDEX = {s: i for i, s in enumerate(STATES)}

ROW = np.dtype([
    ("kind", "u1"), ("sync", "<i8"), ("wall", "<f8"), ("t", "<f8"), ("x", "<f8", (4,)), ("modes", "<f8", (4,)),
    ("tau", "<f8"),
    ("target_tau", "<f8"), ("statusword", "<u2"), ("nmt", "u1"), ("state", "u1"), ("error_code", "<u2"),
    ("error_register", "u1"), ("emcys", "<u4"), ("link_counts", "<i4"), ("motor_counts", "<i4"),
    ("motor_velocity", "<i4"),
])

DOCS = {  # "[unit] meaning" of each field: the schema comments of the recording's /plant channel
    "kind": "[-] 1 a SYNC was handled, 2 a drive event between SYNCs", "sync": "[-] SYNCs received so far",
    "wall": "[s] drive clock (CLOCK_MONOTONIC)", "t": "[s] plant time, 0 at the brake release, NaN while it holds",
    "x": "[rad, rad/s, rad, rad/s] true state q1, dq1, q2, dq2",
    "modes": "[rad, rad/s, rad, rad/s] unmodelled modes: gearbox angle and rate, tip angle and rate (NaN: none)",
    "tau": "[N m] motor torque the drive applies", "target_tau": "[N m] target torque 0x6071 last received",
    "statusword": "[-] 0x6041", "nmt": "[-] NMT state (0x7F pre-operational, 0x05 operational, 0x04 stopped)",
    "state": "[-] CiA 402 state: " + ", ".join(f"{i} {s.value}" for i, s in enumerate(STATES)),
    "error_code": "[-] 0x603F, the last EMCY code", "error_register": "[-] 0x1001",
    "emcys": "[-] EMCY frames sent so far", "link_counts": "[counts] link encoder",
    "motor_counts": "[counts] 0x6064", "motor_velocity": "[counts/s] 0x606C",
}

SYNC_KEYS = ("sync", "wall", "t", "x", "tau", "statusword", "nmt", "link_counts", "motor_counts", "motor_velocity")
TIMELINE_FIELDS = ("kind", "sync", "wall", "t", "tau", "target_tau", "statusword", "nmt", "state", "error_code",
                   "error_register", "emcys")


def npz_arrays(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The arrays of ``plant.npz`` from ``rows`` of :data:`ROW` (the ``meta_*`` scalars are the writer's)."""
    sync = rows[rows["kind"] == KIND_SYNC]
    out: dict[str, Any] = {k: np.ascontiguousarray(sync[k]) for k in SYNC_KEYS}
    if "modes" in (rows.dtype.names or ()):
        out["modes"] = np.ascontiguousarray(sync["modes"])
    out.update({f"drive_{k}": np.ascontiguousarray(rows[k]) for k in TIMELINE_FIELDS})
    return out


def state_names(states: np.ndarray) -> list[str]:
    """The CiA 402 state names of a ``state`` column."""
    return [STATES[int(i)].value for i in states]
