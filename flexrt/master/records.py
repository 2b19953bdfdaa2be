"""Per-cycle records of the control loop in preallocated arrays (no growth in the hot path), and their summary.

One row per cycle (period) that the loop ran, enabling handshake and stop sequence included:

==================== ======== ======================================================================
field                unit     meaning
==================== ======== ======================================================================
cycle                -        cycle index since the first SYNC (skipped periods advance it too)
k                    -        control sample index (t_k = k T), -1 outside control
t                    s        nominal time relative to control start (cycle - cycle of k = 0) * T
wake_lateness_us     us       wake-up time minus the absolute deadline of the cycle
sample_to_command_us us       complete sample (last TPDO's bus/kernel receive stamp) -> RPDO1 sent; NaN if none
compute_us           us       duration of the control step; NaN if not called
y                    rad      link angle (0x60E4:01, from the sample TPDOs); NaN if missed
u                    N m      torque commanded in this cycle's RPDO1
xhat                 rad, /s  observer estimate (q1, dq1, q2, dq2) after the step; NaN if not called
dhat                 N m      lumped disturbance estimate; NaN if not called
q1                   rad      motor position (standard layout: TPDO2); NaN if missed or not mapped
dq1                  rad/s    motor velocity (standard layout: TPDO2); NaN if missed or not mapped
tau_actual           N m      torque actual value from TPDO1; NaN if missed
statusword           -        0x6041 from TPDO1 (0 if missed)
controlword          -        0x6040 sent in this cycle's RPDO1
skipped              -        whole periods skipped (overrun) before this cycle
flags                -        bit set of FLAG_* below
==================== ======== ======================================================================
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.config import RunConfig

FLAG_MISSED = 1  # the sample did not arrive complete by the deadline
FLAG_OVERRUN = 2  # periods were skipped before this cycle
FLAG_BAD_FRAME = 4  # a frame with a wrong DLC / unexpected content was seen (and not used)
FLAG_ENABLING = 8  # enabling handshake (no control yet)
FLAG_STOPPING = 16  # stop sequence
FLAG_SEND_FAILED = 32  # a transmit failed (e.g. ENOBUFS)
FLAG_LATE_FRAME = 64  # a TPDO of an earlier cycle arrived (discarded)

FLAG_NAMES = {FLAG_MISSED: "missed", FLAG_OVERRUN: "overrun", FLAG_BAD_FRAME: "bad_frame",
              FLAG_ENABLING: "enabling", FLAG_STOPPING: "stopping", FLAG_SEND_FAILED: "send_failed",
              FLAG_LATE_FRAME: "late_frame"}

_FLOAT_FIELDS = ("wake_lateness_us", "sample_to_command_us", "compute_us", "y", "u", "dhat", "q1", "dq1",
                 "tau_actual")


def records_capacity(cfg: RunConfig, duration: float, enable_timeout: float) -> int:
    """Rows for the enabling handshake, ``duration`` [s] of control and the stop sequence."""
    per = cfg.period
    enable = 4 * math.ceil(enable_timeout / per) + cfg.hil.max_missed
    return math.ceil(duration / per) + enable + 64


class CycleRecords:
    """Preallocated per-cycle arrays with room for ``capacity`` cycles; ``n`` rows are filled."""

    def __init__(self, capacity: int, period: float) -> None:
        self.capacity = int(capacity)
        self.period = float(period)
        self.n = 0
        self.cycle = np.zeros(capacity, np.int64)
        self.k = np.full(capacity, -1, np.int64)
        for name in _FLOAT_FIELDS:
            setattr(self, name, np.full(capacity, np.nan))
        self.xhat = np.full((capacity, 4), np.nan)
        self.statusword = np.zeros(capacity, np.uint16)
        self.controlword = np.zeros(capacity, np.uint16)
        self.skipped = np.zeros(capacity, np.uint32)
        self.flags = np.zeros(capacity, np.uint8)
        self.control_start_cycle: int | None = None
        # touch every page now so that the cycle never page-faults on first write
        for arr in self.arrays().values():
            arr[...] = arr

    @property
    def full(self) -> bool:
        return self.n >= self.capacity

    def open_row(self, cycle: int, k: int | None = None, wake_lateness_us: float | None = None,
                 skipped: int = 0) -> int:
        """The next row, for cycle ``cycle`` (``k``: its control sample index, None outside control; the wake-up
        lateness [us] if known; periods ``skipped`` before it); its index, or -1 when the records are full."""
        i = self.n
        if i >= self.capacity:
            return -1
        self.n = i + 1
        self.cycle[i] = cycle
        if k is not None:
            self.k[i] = k
        if wake_lateness_us is not None:
            self.wake_lateness_us[i] = wake_lateness_us
        if skipped:
            self.skipped[i] = skipped
        return i

    def put_sample(self, i: int, statusword: int, y: float, tau_actual: float) -> None:
        """Row ``i``'s sample: statusword, link angle ``y`` [rad], torque actual [N m]."""
        self.statusword[i] = statusword
        self.y[i] = y
        self.tau_actual[i] = tau_actual

    def put_step(self, i: int, k: int, u: float, xhat: object, dhat: float) -> None:
        """Row ``i``'s control step: sample index ``k``, command ``u`` [N m], the step's estimates after it."""
        self.k[i] = k
        self.u[i] = u
        self.xhat[i] = xhat
        self.dhat[i] = dhat

    def finish_row(self, i: int, controlword: int, flags: int, held_u: float) -> None:
        """Row ``i`` ends: the controlword sent, the cycle's flags, and ``u`` = ``held_u`` [N m] (the command the
        drive holds) unless the cycle recorded a step output."""
        self.controlword[i] = controlword
        self.flags[i] = flags
        if self.u[i] != self.u[i]:  # NaN: no step this cycle
            self.u[i] = held_u

    def arrays(self) -> dict[str, np.ndarray]:
        names = ("cycle", "k", *_FLOAT_FIELDS, "xhat", "statusword", "controlword", "skipped", "flags")
        return {name: getattr(self, name) for name in names}

    def nominal_time(self) -> np.ndarray:
        """t [s] relative to control start (relative to the first cycle if control never started)."""
        c = self.cycle[: self.n]
        ref = self.control_start_cycle if self.control_start_cycle is not None else (int(c[0]) if self.n else 0)
        return (c - ref) * self.period

    def save(self, path: Path, meta: dict[str, Any]) -> None:
        """Write the filled rows (and ``meta`` as a JSON string under ``meta``) into an .npz file."""
        data = {name: arr[: self.n] for name, arr in self.arrays().items()}
        data["t"] = self.nominal_time()
        data["meta"] = np.array(json.dumps(meta, default=str))
        np.savez(path, **data)


def percentiles(values: np.ndarray) -> dict[str, float | None]:
    """p50 / p99 / p999 / max of the finite values (None if there are none)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"p50": None, "p99": None, "p999": None, "max": None, "count": 0}
    p50, p99, p999 = np.percentile(v, [50.0, 99.0, 99.9])
    return {"p50": _r(p50), "p99": _r(p99), "p999": _r(p999), "max": _r(v.max()), "count": int(v.size)}


def _r(x: float) -> float:
    return round(float(x), 3) if math.isfinite(float(x)) else None  # type: ignore[return-value]


def timing_summary(rec: CycleRecords) -> dict[str, Any]:
    """Timing figures of the control cycles (k >= 0): counts and lateness / latency / compute percentiles."""
    n = rec.n
    control = rec.k[:n] >= 0
    flags = rec.flags[:n]
    ctl_flags = flags[control]
    cycles = int(control.sum())
    missed = int(((ctl_flags & FLAG_MISSED) != 0).sum())
    return {
        "cycles": cycles,
        "cycles_total": int(n),
        "missed": missed,
        "missed_fraction": missed / cycles if cycles else None,
        "overruns": int(((flags & FLAG_OVERRUN) != 0).sum()),
        "skipped_periods": int(rec.skipped[:n].sum()),
        "bad_frames_cycles": int(((flags & FLAG_BAD_FRAME) != 0).sum()),
        "late_frame_cycles": int(((flags & FLAG_LATE_FRAME) != 0).sum()),
        "send_failures": int(((flags & FLAG_SEND_FAILED) != 0).sum()),
        "wake_lateness_us": percentiles(rec.wake_lateness_us[:n][control]),
        "sample_to_command_us": percentiles(rec.sample_to_command_us[:n][control]),
        "compute_us": percentiles(rec.compute_us[:n][control]),
    }
