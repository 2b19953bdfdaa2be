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
sample_offset_us     us       the sample's instant off the k T grid as the step was told (sensing.timestamps); NaN
                              if no step ran on a sample
sync_before          s        loop clock just before this cycle's SYNC was sent; NaN if none
sync_after           s        loop clock just after it was sent (the ``sync_send`` stamp)
sync_echo            s        the bus stamp of its own echo, on the loop clock (the ``sync_echo`` stamp); NaN if none
controlword          -        0x6040 sent in this cycle's RPDO1
skipped              -        whole periods skipped (overrun) before this cycle
flags                -        bit set of FLAG_* below
==================== ======== ======================================================================

The rows live in one preallocated structured array (:data:`ROW`; every field above an attribute viewing it), so
that the flight recorder (:meth:`CycleRecords.stream_to`, :meth:`CycleRecords.stream`) appends the rows finished
since its last flush to ``records.stream`` (:mod:`flexrt.recording.stream`) with one ``os.write`` of a slice:
no copy, no allocation that lasts, at most every :data:`FLUSH_INTERVAL`. ``records.npz`` (:meth:`CycleRecords.save`)
stays the finished form, with the same arrays as before; :func:`records_from_stream` rebuilds it after a SIGKILL.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.master import pdomap
from flexrt.model.scaling import Scaling
from flexrt.recording.stream import StreamWriter

FLAG_MISSED = 1  # the sample did not arrive complete by the deadline
FLAG_OVERRUN = 2  # periods were skipped before this cycle
FLAG_BAD_FRAME = 4  # a frame with a wrong DLC / unexpected content was seen (and not used)
FLAG_ENABLING = 8  # enabling handshake (no control yet)
FLAG_STOPPING = 16  # stop sequence
FLAG_SEND_FAILED = 32  # a transmit failed (e.g. ENOBUFS)
FLAG_LATE_FRAME = 64  # a TPDO of an earlier cycle arrived (discarded)
FLAG_IMPLAUSIBLE = 128  # the sample was off the observer's prediction beyond the gate: not used (also missed)

FLAG_NAMES = {FLAG_MISSED: "missed", FLAG_OVERRUN: "overrun", FLAG_BAD_FRAME: "bad_frame",
              FLAG_ENABLING: "enabling", FLAG_STOPPING: "stopping", FLAG_SEND_FAILED: "send_failed",
              FLAG_LATE_FRAME: "late_frame", FLAG_IMPLAUSIBLE: "implausible"}

_FLOAT_FIELDS = ("wake_lateness_us", "sample_to_command_us", "compute_us", "y", "u", "dhat", "q1", "dq1",
                 "tau_actual", "sample_offset_us", "sync_before", "sync_after", "sync_echo")
_NAMES = ("cycle", "k", *_FLOAT_FIELDS, "xhat", "statusword", "controlword", "skipped", "flags")
ROW = np.dtype([("cycle", "<i8"), ("k", "<i8"), *((f, "<f8") for f in _FLOAT_FIELDS), ("xhat", "<f8", (4,)),
                ("statusword", "<u2"), ("controlword", "<u2"), ("skipped", "<u4"), ("flags", "u1")])
DOCS = {  # "[unit] meaning" of each field: the schema comments of the recording's /records channel
    "cycle": "[-] cycle index since the first SYNC", "k": "[-] control sample index, -1 outside control",
    "wake_lateness_us": "[us] wake-up time minus the cycle's deadline",
    "sample_to_command_us": "[us] complete sample's receive stamp to RPDO1 sent; NaN if none",
    "compute_us": "[us] duration of the control step; NaN if not called", "y": "[rad] link angle (0x60E4:01)",
    "u": "[N m] torque commanded in this cycle's RPDO1", "dhat": "[N m] lumped disturbance estimate",
    "q1": "[rad] motor position (0x6064)", "dq1": "[rad/s] motor velocity (0x606C)",
    "tau_actual": "[N m] torque actual value (0x6077)",
    "sample_offset_us": "[us] the sample's instant off the k T grid as the step was told",
    "sync_before": "[s] loop clock (CLOCK_MONOTONIC) just before this cycle's SYNC was sent",
    "sync_after": "[s] loop clock just after the SYNC was sent", "sync_echo": "[s] the SYNC echo's bus stamp",
    "xhat": "[rad, rad/s, rad, rad/s] observer estimate q1, dq1, q2, dq2 after the step",
    "statusword": "[-] 0x6041 from TPDO1 (0 if missed)", "controlword": "[-] 0x6040 sent in RPDO1",
    "skipped": "[-] whole periods skipped before this cycle",
    "flags": "[-] bits: 1 missed, 2 overrun, 4 bad frame, 8 enabling, 16 stopping, 32 send failed, 64 late frame, "
             "128 implausible",
}
STREAM_KIND = "records"
FLUSH_INTERVAL = 0.05  # [s] between two flushes of the stream (the issue allows 100 ms of loss)


def records_capacity(cfg: RunConfig, duration: float, enable_timeout: float) -> int:
    """Rows for the enabling handshake, ``duration`` [s] of control and the stop sequence."""
    per = cfg.period
    enable = 4 * math.ceil(enable_timeout / per) + cfg.supervision.max_missed
    return math.ceil(duration / per) + enable + 64


class CycleRecords:
    """Preallocated per-cycle arrays with room for ``capacity`` cycles; ``n`` rows are filled."""

    def __init__(self, capacity: int, period: float) -> None:
        self.capacity = int(capacity)
        self.period = float(period)
        self.n = 0
        self.rows = np.zeros(capacity, ROW)  # every page touched below: the cycle never page-faults on first write
        for name in _NAMES:
            setattr(self, name, self.rows[name])
        self.k[:] = -1
        for name in (*_FLOAT_FIELDS, "xhat"):
            getattr(self, name)[...] = np.nan
        self.control_start_cycle: int | None = None
        self.stream_writer: StreamWriter | None = None
        self.stream_error: str | None = None  # why streaming stopped (it never stops the loop)
        self._flushed = 0  # rows already in the stream
        self._next_flush = math.inf  # [s, loop clock] when the next flush is due (inf: not streaming)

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

    def put_raw_sample(self, i: int, values: list[int], scaling: Scaling, motor: bool,
                       motor_velocity: bool | None = None) -> None:
        """Row ``i``'s sample from its raw values (:data:`~flexrt.master.pdomap.SAMPLE_FIELDS` slots), in SI; the
        motor's angle too when the layout samples it (``motor``), and its velocity when it samples that
        (``motor_velocity``; None: as ``motor``). What a layout leaves out stays NaN."""
        self.put_sample(i, values[pdomap.SW], scaling.link_rad(values[pdomap.Q2]),
                        scaling.torque_si(values[pdomap.TQ]))
        if motor:
            self.q1[i] = scaling.motor_rad(values[pdomap.Q1])
        if motor if motor_velocity is None else motor_velocity:
            self.dq1[i] = scaling.motor_rad(values[pdomap.DQ1])

    def put_step(self, i: int, k: int, u: float, xhat: object, dhat: float, offset: float = math.nan) -> None:
        """Row ``i``'s control step: sample index ``k``, command ``u`` [N m], the step's estimates after it, the
        sample's ``offset`` from the grid it was told [s]."""
        self.k[i] = k
        self.sample_offset_us[i] = offset * 1e6
        self.u[i] = u
        self.xhat[i] = xhat
        self.dhat[i] = dhat

    def put_stamps(self, i: int, before: float, after: float, echo: float) -> None:
        """Row ``i``'s SYNC stamps [s, loop clock]: just before and after it was sent, its echo's (NaN: none)."""
        self.sync_before[i] = before
        self.sync_after[i] = after
        self.sync_echo[i] = echo

    def finish_row(self, i: int, controlword: int, flags: int, held_u: float) -> None:
        """Row ``i`` ends: the controlword sent, the cycle's flags, and ``u`` = ``held_u`` [N m] (the command the
        drive holds) unless the cycle recorded a step output."""
        self.controlword[i] = controlword
        self.flags[i] = flags
        if self.u[i] != self.u[i]:  # NaN: no step this cycle
            self.u[i] = held_u

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in _NAMES}

    # ------------------------------------------------------------------ the flight recorder

    def stream_to(self, path: Path, meta: dict[str, Any]) -> None:
        """Stream the rows to ``path`` from now on (``meta`` in its header); ``OSError`` if it cannot be opened."""
        head = {"period": self.period, "flush_interval": FLUSH_INTERVAL, "docs": DOCS,
                "opened_monotonic": time.monotonic(), "opened_unix": time.time(), **meta}
        self.stream_writer = StreamWriter(path, ROW, STREAM_KIND, head)
        self._flushed = 0
        self._next_flush = -math.inf

    def stream(self, now: float) -> None:
        """Once per cycle, after its RPDO1 went out (all rows so far finished): flush if one is due at ``now`` [s].
        Costs a comparison when none is (and when not streaming)."""
        if now >= self._next_flush:
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        """Append the rows finished since the last flush (rows ``< n``) to the stream; next one due
        :data:`FLUSH_INTERVAL` after ``now`` [s]. A failing write ends the streaming (``stream_error``)."""
        writer = self.stream_writer
        if writer is None:
            return
        self._next_flush = math.inf if now is None else now + FLUSH_INTERVAL
        n, done = self.n, self._flushed
        if n > done:
            try:
                writer.write(self.rows[done:n])
            except OSError as e:
                self.stream_error = f"{writer.path}: {e.strerror or e}"
                self.close_stream()
                return
            self._flushed = n

    def close_stream(self) -> None:
        """Last flush and close (the stream file stays beside the .npz)."""
        self.flush()
        writer, self.stream_writer = self.stream_writer, None
        self._next_flush = math.inf
        if writer is not None:
            writer.close()

    def nominal_time(self) -> np.ndarray:
        """t [s] relative to control start (relative to the first cycle if control never started)."""
        c = self.cycle[: self.n]
        ref = self.control_start_cycle if self.control_start_cycle is not None else (int(c[0]) if self.n else 0)
        return (c - ref) * self.period

    def save(self, path: Path, meta: dict[str, Any]) -> None:
        """Close the stream, then write the filled rows (and ``meta`` as a JSON string under ``meta``) into an .npz
        file."""
        self.close_stream()
        data = {name: arr[: self.n] for name, arr in self.arrays().items()}
        data["t"] = self.nominal_time()
        data["meta"] = np.array(json.dumps(meta, default=str))
        np.savez(path, **data)


def records_from_stream(rows: np.ndarray, period: float) -> CycleRecords:
    """The records of ``rows`` read back from a stream (:data:`ROW`), with the control start found in them."""
    rec = CycleRecords(len(rows), period)
    rec.rows[:] = rows
    rec.n = len(rows)
    control = np.flatnonzero(rec.k >= 0)
    if control.size:
        j = int(control[0])
        rec.control_start_cycle = int(rec.cycle[j] - rec.k[j])
    return rec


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
        # periods skipped inside control (cycles + skipped_periods = the control periods: the first control row's
        # skips happened while enabling); all phases in skipped_periods_total
        "skipped_periods": int(rec.skipped[:n][control][1:].sum()),
        "skipped_periods_total": int(rec.skipped[:n].sum()),
        "bad_frames_cycles": int(((flags & FLAG_BAD_FRAME) != 0).sum()),
        "late_frame_cycles": int(((flags & FLAG_LATE_FRAME) != 0).sum()),
        "send_failures": int(((flags & FLAG_SEND_FAILED) != 0).sum()),
        "wake_lateness_us": percentiles(rec.wake_lateness_us[:n][control]),
        "sample_to_command_us": percentiles(rec.sample_to_command_us[:n][control]),
        "compute_us": percentiles(rec.compute_us[:n][control]),
    }
