"""The fixed-rate control cycle on raw python-can frames: SYNC -> TPDOs -> control step -> RPDO1.

One cycle (period T) in phases, so that a lockstep test can interleave a drive emulator by hand:

1. :meth:`ControlLoop.begin_cycle` - account for the wake-up (lateness vs the absolute deadline, skipped periods);
2. :meth:`ControlLoop.send_sync` - drain stale frames, send SYNC (DLC 0, one prebuilt message);
3. :meth:`ControlLoop.collect` - receive the sample's TPDOs until a deadline (``hil.deadline_fraction`` of the period);
4. :meth:`ControlLoop.command` - enabling handshake, or ``u = step(k, y)`` and RPDO1; watchdogs; the record row.

:meth:`ControlLoop.run` drives the phases from a periodic timer and always ends with :meth:`ControlLoop.stop_sequence`
(torque 0, controlword 0x06 then 0x00, NMT pre-operational, SYNC stopped). Problems inside the cycle are counted;
only watchdogs (K consecutive missed samples, fault bit, EMCY, error frame, persistent transmit failure, heartbeat
loss, following error beyond ``hil.max_following_error``, the step's estimate or law output beyond the
``divergence`` bounds) end a run, with :class:`~flexrt.errors.SafetyStop`. The bus is the loop's own, filtered to
the drive's sample TPDOs, EMCY and heartbeat (:func:`loop_filters`). Which TPDOs make a sample is ``drive.pdo_layout``
(:mod:`flexrt.master.pdomap`): TPDO1-3 (``standard``) or one 8-byte TPDO1 (``compact``).

Stale frames: a TPDO of an earlier cycle is never used. Frames queued before SYNC are drained and dropped; after
SYNC a sample must arrive in the drive's order TPDO1, TPDO2, TPDO3 (a TPDO2/3 without its TPDO1 is the tail of an
earlier cycle; a second TPDO1 restarts the sample), and a TPDO whose bus timestamp is older than this cycle's SYNC
send time (when the bus stamps frames on the host's ``time.time()`` clock, as socketcan, virtual and
python-can-remote do) is dropped too. Such frames are counted in ``late_frames`` / ``FLAG_LATE_FRAME``.

Master heartbeat: with ``master_heartbeat=(master node id, period [s])`` the loop sends it itself, as a raw frame
after the cycle's RPDO1 whenever a period has passed (no thread, no bus of the bring-up's), so the bring-up Bus can
be closed before the cycle starts.
"""

from __future__ import annotations

import contextlib
import math
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Protocol

import can

from flexrt.bus.resolve import exact_filters
from flexrt.config import RunConfig
from flexrt.errors import BringUpError, SafetyStop
from flexrt.master import pdomap
from flexrt.master.records import (
    FLAG_BAD_FRAME,
    FLAG_ENABLING,
    FLAG_LATE_FRAME,
    FLAG_MISSED,
    FLAG_OVERRUN,
    FLAG_SEND_FAILED,
    FLAG_STOPPING,
    CycleRecords,
)
from flexrt.model.build import make_reference
from flexrt.model.scaling import Scaling
from flexrt.protocol import cia301, codec
from flexrt.protocol import cia402 as c
from flexrt.rt.timer import Clock, PeriodicTimer

# enabling handshake: command -> the state that confirms it
ENABLE_STEPS = {
    c.CW_SHUTDOWN: ("shutdown", c.DriveState.READY_TO_SWITCH_ON),
    c.CW_SWITCH_ON: ("switch on", c.DriveState.SWITCHED_ON),
    c.CW_ENABLE_OPERATION: ("enable operation", c.DriveState.OPERATION_ENABLED),
}
NEXT_COMMAND = {c.CW_DISABLE_VOLTAGE: c.CW_SHUTDOWN, c.CW_SHUTDOWN: c.CW_SWITCH_ON,
                c.CW_SWITCH_ON: c.CW_ENABLE_OPERATION}

class ControlStep(Protocol):
    """The control law: ``u = step(k, y)`` [N m] from the link angle y [rad] at t_k = k T."""

    xhat: Sequence[float]
    dhat: float

    def reset(self) -> None: ...

    def __call__(self, k: int, y: float | None) -> float: ...  # y None: no sample this period (coast)

    def coast(self, k: int) -> None: ...  # period k passed with no SYNC (skipped): nothing sent, the drive held

    def diverged(self) -> bool: ...  # estimate or law output beyond sane bounds, or not finite


class Phase(Enum):
    ENABLING = "enabling"
    CONTROL = "control"
    STOPPING = "stopping"
    DONE = "done"


@dataclass
class LoopResult:
    """How :meth:`ControlLoop.run` ended: ``completed`` (the whole duration) or ``reason``."""

    completed: bool
    reason: str
    signal: int | None = None


def loop_filters(node_id: int, layout: str = "standard") -> list[dict]:
    """Receive filters of the cycle's Bus: exactly the sample's TPDOs (``layout``), EMCY and heartbeat of the
    drive."""
    return exact_filters([p.cob_id for p in pdomap.sample_pdos(node_id, layout)]
                         + [cia301.EMCY_BASE + node_id, cia301.HEARTBEAT_BASE + node_id])


def records_capacity(cfg: RunConfig, duration: float, enable_timeout: float) -> int:
    """Rows for the enabling handshake, ``duration`` [s] of control and the stop sequence."""
    per = cfg.period
    enable = 4 * math.ceil(enable_timeout / per) + cfg.hil.max_missed
    return math.ceil(duration / per) + enable + 64


class ControlLoop:
    """The cycle on its own python-can Bus; see the module docstring for the phases.

    ``clock`` [s, monotonic] is injectable (lockstep tests). ``duration`` [s] of control after the enabling
    handshake; ``enable_timeout`` [s] per handshake step; ``heartbeat_timeout`` [s] without a drive heartbeat
    (None: off; default max(3 heartbeat periods, 0x1016 timeout)).
    """

    def __init__(self, cfg: RunConfig, bus: can.BusABC, step: ControlStep, scaling: Scaling, *,
                 duration: float | None = None, clock: Clock = time.monotonic, records: CycleRecords | None = None,
                 enable_timeout: float = 2.0, heartbeat_timeout: float | None = -1.0,
                 max_send_failures: int = 3, master_heartbeat: tuple[int, float] | None = None) -> None:
        d = cfg.drive
        self.cfg = cfg
        self.bus = bus
        self.step = step
        self.scaling = scaling
        self.node_id = n = d.node_id
        self.period = cfg.period  # control period [s] (t_k = k T)
        self.wall_period = cfg.period * cfg.hil.time_scale  # cycle period on the wall clock [s]
        self.window = cfg.hil.deadline_fraction * self.wall_period
        self.duration = cfg.hil.duration if duration is None else duration
        self.n_control = max(1, round(self.duration / self.period))
        self.max_missed = cfg.hil.max_missed
        self.max_following_error = cfg.hil.max_following_error
        self._reference = make_reference(cfg)
        self.enable_cycles = max(1, math.ceil(enable_timeout / self.wall_period))
        self.enable_timeout = enable_timeout
        if heartbeat_timeout is not None and heartbeat_timeout < 0:
            heartbeat_timeout = max(3 * d.heartbeat_ms, d.heartbeat_timeout_ms) / 1000.0
        self.heartbeat_timeout = heartbeat_timeout
        self.max_send_failures = max_send_failures
        self.clock = clock
        self.records = records or CycleRecords(records_capacity(cfg, self.duration, enable_timeout), cfg.period)
        self.emcy_id, self.heartbeat_id = cia301.EMCY_BASE + n, cia301.HEARTBEAT_BASE + n
        # the sample's TPDOs (drive.pdo_layout), in the drive's order: COB-ID -> (its bit, the bits that must
        # precede it, DLC, unpack, sample slots)
        pdos = pdomap.sample_pdos(n, d.pdo_layout)
        self._tpdo = {p.cob_id: (1 << j, (1 << j) - 1, p.layout.size, p.layout.unpack_from, p.fields)
                      for j, p in enumerate(pdos) if p.layout is not None}
        self._got_all = (1 << len(pdos)) - 1
        self._has_motor = any(pdomap.Q1 in p.fields for p in pdos)
        # prebuilt frames, reused every cycle
        self._sync = can.Message(arbitration_id=cia301.SYNC_ID, dlc=0, data=b"", is_extended_id=False)
        self._rpdo = can.Message(arbitration_id=cia301.RPDO1_BASE + n, data=bytearray(codec.RPDO1.size),
                                 is_extended_id=False)
        self._nmt_preop = can.Message(arbitration_id=cia301.NMT_ID, data=codec.NMT.pack(cia301.NMT_PRE_OPERATIONAL, n),
                                      is_extended_id=False)
        self._pack_rpdo = codec.RPDO1.pack_into
        self._heartbeat: can.Message | None = None
        self._heartbeat_period = 0.0
        self._next_heartbeat = -math.inf
        if master_heartbeat is not None:
            master_id, self._heartbeat_period = master_heartbeat
            self._heartbeat = can.Message(arbitration_id=cia301.HEARTBEAT_BASE + master_id,
                                          data=bytes([cia301.HB_OPERATIONAL]), is_extended_id=False)
        self._sync_wall = 0.0  # time.time() just before this cycle's SYNC was sent
        self._wall = time.time
        self.heartbeat_failures = 0
        self.phase = Phase.ENABLING
        self.cycle = -1  # cycle index since the first SYNC
        self.k = -1  # control sample index
        self._k0_cycle = 0
        self.controlword = c.CW_DISABLE_VOLTAGE
        self.torque_raw = 0
        self.u = 0.0
        self._enable_since = 0
        # per-cycle scratch
        self._row = -1
        self._got = 0
        self._sample_time = 0.0
        self._sample = [0] * len(pdomap.SAMPLE_FIELDS)  # raw values of this cycle's TPDOs (pdomap slots)
        self._flags = 0
        # counters
        self.missed = 0
        self.consecutive_missed = 0
        self.overruns = 0
        self.skipped = 0
        self.bad_frames = 0
        self.late_frames = 0
        self.send_failures = 0
        self._consecutive_send_failures = 0
        self._nmt_operational_seen = False
        self._last_heartbeat = clock()
        self.diverged_at: float | None = None  # [s] control time at which the step diverged (run stopped)
        self._stop_request: str | None = None
        self._stop_signal: int | None = None
        self.end_reason = ""

    # ------------------------------------------------------------------ phases

    def begin_cycle(self, expirations: int = 1, wake: float | None = None, deadline: float | None = None) -> None:
        """Start a cycle: ``expirations`` periods since the last one (> 1: overrun, skipped), wake vs deadline [s]."""
        self.cycle += expirations
        if not self._flags & FLAG_SEND_FAILED:  # the previous cycle sent everything
            self._consecutive_send_failures = 0
        rec = self.records
        i = rec.n
        if i >= rec.capacity:
            self._row = -1
        else:
            self._row = i
            rec.n = i + 1
            rec.cycle[i] = self.cycle
            if self.phase is Phase.CONTROL:  # missed samples of the control phase keep their k too
                rec.k[i] = self.cycle - self._k0_cycle
            if wake is not None and deadline is not None:
                rec.wake_lateness_us[i] = (wake - deadline) * 1e6
        flags = 0
        if expirations > 1:
            self.overruns += 1
            self.skipped += expirations - 1
            flags = FLAG_OVERRUN
            if self._row >= 0:
                rec.skipped[i] = expirations - 1
            if self.phase is Phase.CONTROL:
                # no SYNC went out for the skipped periods (no catch-up burst), but time passed under the held
                # torque: the step coasts through them so that its observer stays on the plant's time
                for cycle in range(self.cycle - expirations + 1, self.cycle):
                    self.step.coast(cycle - self._k0_cycle)
        if self.phase is Phase.ENABLING:
            flags |= FLAG_ENABLING
        elif self.phase is Phase.STOPPING:
            flags |= FLAG_STOPPING
        self._flags = flags
        self._got = 0

    def send_sync(self) -> None:
        """Discard frames left from earlier cycles (EMCY/heartbeat still handled), then send SYNC."""
        recv = self.bus.recv
        stopping = self.phase is Phase.STOPPING
        while True:
            msg = recv(0.0)
            if msg is None:
                break
            if stopping:  # an EMCY / error frame must not keep the stop sequence's SYNC (and so its RPDO) back
                with contextlib.suppress(SafetyStop):
                    self._handle(msg)
            else:
                self._handle(msg)
        if self._got:
            self.late_frames += 1
            self._flags |= FLAG_LATE_FRAME
            self._got = 0
        self._sync_wall = self._wall()
        self._send(self._sync)

    def collect(self, until: float) -> bool:
        """Receive the sample's TPDOs until the absolute time ``until`` [s]; True if the sample is complete."""
        recv, clock = self.bus.recv, self.clock
        got_all = self._got_all
        while self._got != got_all:
            remaining = until - clock()
            msg = recv(remaining if remaining > 0.0 else 0.0)
            if msg is None:
                if remaining <= 0.0:
                    break
                continue
            self._handle(msg)
            if self._got == got_all:
                self._sample_time = self._received_at(msg)
        return self._got == got_all

    def _received_at(self, msg: can.Message) -> float:
        """When ``msg`` reached the bus, on the loop clock: its bus timestamp (socketcan: the kernel's receive
        stamp, SO_TIMESTAMP, on ``time.time()``'s clock) moved back by its age; the dequeue time if the bus does
        not stamp on the host clock. Measured from the dequeue, sample-to-command would hide the receive wake-up
        (about 1 ms on the TCG micro-VM's vcan0)."""
        now = self.clock()
        age = self._wall() - msg.timestamp
        if 0.0 < age < 1.0:
            return now - age
        return now

    def command(self) -> None:
        """Act on this cycle's sample: handshake or control step, RPDO1, watchdogs, the record row."""
        i = self._row
        rec = self.records
        if self.heartbeat_timeout is not None and self.clock() - self._last_heartbeat > self.heartbeat_timeout:
            self._finish_row(i)
            raise SafetyStop(f"no heartbeat from drive node {self.node_id} for {self.heartbeat_timeout:g} s")
        if self._got != self._got_all:
            self._missed(i)
            return
        self.consecutive_missed = 0
        sample = self._sample
        sw = sample[pdomap.SW]
        if i >= 0:
            rec.statusword[i] = sw
            rec.y[i] = self.scaling.link_rad(sample[pdomap.Q2])
            if self._has_motor:
                rec.q1[i] = self.scaling.motor_rad(sample[pdomap.Q1])
                rec.dq1[i] = self.scaling.motor_rad(sample[pdomap.DQ1])
            rec.tau_actual[i] = self.scaling.torque_si(sample[pdomap.TQ])
        if self.phase is Phase.ENABLING:
            self._enabling(i, sw)
            if self.phase is not Phase.CONTROL:
                return
        elif self.phase is Phase.STOPPING:
            self._send_rpdo()
            self._finish_row(i)
            return
        if sw & c.SW_FAULT:
            self._finish_row(i)
            raise SafetyStop(f"drive node {self.node_id} reports a fault (statusword 0x{sw:04X})")
        if not c.operation_enabled(sw):
            state = c.decode_state(sw)
            self._finish_row(i)
            raise SafetyStop(f"drive node {self.node_id} left operation enabled: "
                             f"'{state.value if state else 'unknown'}' (statusword 0x{sw:04X})")
        # control
        k = self.k = self.cycle - self._k0_cycle
        clock = self.clock
        y = self.scaling.link_rad(sample[pdomap.Q2])
        lim = self.max_following_error
        if lim is not None:
            e = y - self._reference(k * self.period)[0]
            if not -lim <= e <= lim:
                self._finish_row(i)
                raise SafetyStop(f"following error {e:+.3f} rad at t = {k * self.period:.3f} s, beyond "
                                 f"hil.max_following_error {lim:g} rad")
        t0 = clock()
        u = self.step(k, y)
        t1 = clock()
        if self.step.diverged():
            self._diverged(i, k)
        raw = int(self.scaling.torque_raw(u))
        self.u = u
        self.torque_raw = raw
        self._send_rpdo()
        t2 = clock()
        if i >= 0:
            rec.k[i] = k
            rec.compute_us[i] = (t1 - t0) * 1e6
            rec.sample_to_command_us[i] = (t2 - self._sample_time) * 1e6
            rec.u[i] = u
            rec.xhat[i] = self.step.xhat
            rec.dhat[i] = self.step.dhat
            self._finish_row(i)
        if k + 1 >= self.n_control or (i >= 0 and rec.n >= rec.capacity - 8):
            self.phase = Phase.STOPPING
            self.end_reason = "completed"

    # ------------------------------------------------------------------ helpers of the phases

    def _handle(self, msg: can.Message) -> None:
        """Decode one received frame; TPDOs set the sample, EMCY/error frames stop, anything odd is counted."""
        aid = msg.arbitration_id
        if msg.is_error_frame:
            raise SafetyStop(f"CAN error frame on the bus (id 0x{aid:08X}, data {bytes(msg.data).hex()})")
        data = msg.data
        dlc = len(data)
        if msg.is_remote_frame or msg.is_extended_id:
            self._bad()
            return
        tpdo = self._tpdo.get(aid)
        if tpdo is not None:
            bit, before, size, unpack, fields = tpdo
            if dlc != size:
                self._bad()
            elif self._stale(msg) or (before and self._got != before):  # old, or a later TPDO without its
                self._late()  # predecessors (an earlier cycle's tail)
            else:
                if not before and self._got:  # a second first TPDO: what came before it was an earlier cycle's
                    self._late()
                sample = self._sample
                for slot, value in zip(fields, unpack(data), strict=True):
                    sample[slot] = value
                self._got = before | bit
                if self._got == self._got_all:
                    self._nmt_operational_seen = True
        elif aid == self.emcy_id:
            if dlc != 8:
                self._bad()
                return
            code, reg, _ = codec.EMCY.unpack_from(data)
            if code != cia301.EMCY_NO_ERROR:
                name = cia301.EMCY_NAMES.get(code, "vendor specific")
                raise SafetyStop(f"EMCY from drive node {self.node_id}: code 0x{code:04X} ({name}), "
                                 f"error register 0x{reg:02X}")
        elif aid == self.heartbeat_id:
            if dlc != 1:
                self._bad()
                return
            self._last_heartbeat = self.clock()
            state = data[0] & 0x7F
            if state == cia301.HB_OPERATIONAL:
                self._nmt_operational_seen = True
            elif self._nmt_operational_seen and self.phase is not Phase.STOPPING:
                raise SafetyStop(f"drive node {self.node_id} left NMT operational (heartbeat: "
                                 f"{cia301.HB_STATE_NAMES.get(state, hex(state))})")
        else:
            self._bad()

    def _stale(self, msg: can.Message) -> bool:
        """The frame was on the bus before this cycle's SYNC was sent (bus timestamps on the host clock only)."""
        sent = self._sync_wall
        return sent - 1.0 < msg.timestamp < sent

    def _late(self) -> None:
        self.late_frames += 1
        self._flags |= FLAG_LATE_FRAME

    def send_heartbeat(self, now: float) -> None:
        """The master heartbeat, if one is due at ``now`` [s, loop clock]; never raises (the drive watches it)."""
        if self._heartbeat is None or now < self._next_heartbeat:
            return
        period = self._heartbeat_period
        # on the period grid, but never a burst after a stall
        self._next_heartbeat = max(self._next_heartbeat + period, now + 0.5 * period)
        try:
            self.bus.send(self._heartbeat)
        except Exception:  # noqa: BLE001 - a lost heartbeat is the drive watchdog's business
            self.heartbeat_failures += 1

    def _bad(self) -> None:
        self.bad_frames += 1
        self._flags |= FLAG_BAD_FRAME

    def _send(self, msg: can.Message) -> bool:
        try:
            self.bus.send(msg)
        except can.CanError as e:
            self.send_failures += 1
            self._consecutive_send_failures += 1
            self._flags |= FLAG_SEND_FAILED | FLAG_OVERRUN
            if self._consecutive_send_failures >= self.max_send_failures and self.phase is not Phase.STOPPING:
                raise SafetyStop(f"CAN transmit failing ({self._consecutive_send_failures} in consecutive cycles): "
                                 f"{str(e) or type(e).__name__}") from None
            return False
        return True

    def _send_rpdo(self) -> bool:
        self._pack_rpdo(self._rpdo.data, 0, self.controlword, self.torque_raw)
        return self._send(self._rpdo)

    def _finish_row(self, i: int) -> None:
        if i >= 0:
            rec = self.records
            rec.controlword[i] = self.controlword
            rec.flags[i] = self._flags
            if rec.u[i] != rec.u[i]:  # NaN: no step this cycle, the held command
                rec.u[i] = self.scaling.torque_si(self.torque_raw)

    def _missed(self, i: int) -> None:
        """No complete sample by the deadline: in control the step coasts on its observer's prediction (no
        measurement) and its command is sent; otherwise the last command is repeated (feeds the drive's RPDO
        watchdog). K consecutive misses end the run."""
        self.missed += 1
        self.consecutive_missed += 1
        self._flags |= FLAG_MISSED
        if self.consecutive_missed >= self.max_missed and self.phase is not Phase.STOPPING:
            self._send_rpdo()
            self._finish_row(i)
            raise SafetyStop(f"no samples from drive node {self.node_id} for {self.consecutive_missed} periods")
        if self.phase is Phase.CONTROL:
            k = self.k = self.cycle - self._k0_cycle
            u = self.step(k, None)
            if self.step.diverged():
                self._diverged(i, k)
            self.u = u
            self.torque_raw = int(self.scaling.torque_raw(u))
            if i >= 0:
                rec = self.records
                rec.k[i] = k
                rec.u[i] = u
                rec.xhat[i] = self.step.xhat
                rec.dhat[i] = self.step.dhat
        self._send_rpdo()
        self._finish_row(i)
        if self.phase is Phase.CONTROL and self.k + 1 >= self.n_control:
            self.phase = Phase.STOPPING
            self.end_reason = "completed"

    def _diverged(self, i: int, k: int) -> None:
        """The control step's output is unusable: no RPDO with it; the stop sequence sends torque 0."""
        self._finish_row(i)
        self.diverged_at = k * self.period
        raise SafetyStop(f"the controller diverged at t = {k * self.period:.3f} s (estimate or law output beyond "
                         f"the divergence bounds, or not finite); torque set to 0")

    def _enabling(self, i: int, sw: int) -> None:
        state = c.decode_state(sw)
        cw = self.controlword
        if state is c.DriveState.FAULT or state is c.DriveState.FAULT_REACTION_ACTIVE:
            self._finish_row(i)
            raise BringUpError(f"enabling: drive node {self.node_id} is in '{state.value}' (statusword 0x{sw:04X})")
        if cw == c.CW_DISABLE_VOLTAGE:
            confirmed = state is c.DriveState.SWITCH_ON_DISABLED
            step_name = "disable voltage (0x00)"
        else:
            name, target = ENABLE_STEPS[cw]
            confirmed = state is target
            step_name = f"{name} (0x{cw:02X})"
        if confirmed and cw == c.CW_ENABLE_OPERATION:
            self.phase = Phase.CONTROL
            self._k0_cycle = self.cycle
            self.records.control_start_cycle = self.cycle
            self._flags &= ~FLAG_ENABLING
            self.step.reset()
            return
        if confirmed:
            self.controlword = NEXT_COMMAND[cw]
            self._enable_since = self.cycle
        elif self.cycle - self._enable_since > self.enable_cycles:
            self._finish_row(i)
            seen = state.value if state is not None else "unknown"
            raise BringUpError(f"enabling step '{step_name}': drive node {self.node_id} still in '{seen}' "
                               f"(statusword 0x{sw:04X}) after {self.enable_timeout:g} s")
        self.torque_raw = 0
        self._send_rpdo()
        self._finish_row(i)

    # ------------------------------------------------------------------ run and stop

    def request_stop(self, reason: str, signum: int | None = None) -> None:
        """Ask the running loop to stop at the next cycle (safe from signal handlers)."""
        self._stop_request = reason
        self._stop_signal = signum

    def run(self, timer: PeriodicTimer, first_deadline: float | None = None) -> LoopResult:
        """Cycle until the duration is done, a stop is requested or a watchdog fires; always stop safely.

        Watchdog stops re-raise their SafetyStop / BringUpError after the stop sequence.
        """
        self._last_heartbeat = self.clock()
        timer.start(first_deadline)
        window = self.window
        try:
            while self.phase is Phase.ENABLING or self.phase is Phase.CONTROL:
                if self._stop_request is not None:
                    self.end_reason = self._stop_request
                    break
                expirations = timer.wait()
                deadline = timer.deadline
                self.begin_cycle(expirations, self.clock(), deadline)
                self.send_sync()
                self.collect(deadline + window)
                self.command()
                self.send_heartbeat(self.clock())
        except BaseException as e:
            self.end_reason = str(e) or type(e).__name__
            raise
        finally:
            self.stop_sequence(timer)
        return LoopResult(self.end_reason == "completed", self.end_reason, self._stop_signal)

    def stop_sequence(self, timer: PeriodicTimer | None = None) -> None:
        """Torque 0 now; then, one SYNC period each, controlword 0x06, 0x00, NMT pre-operational; SYNC ends.

        Never raises (a dead bus only makes the sends fail); the cycles are recorded with FLAG_STOPPING.
        """
        if self.phase is not Phase.STOPPING and self.phase is not Phase.DONE:
            self._finish_row(self._row)  # the cycle a watchdog interrupted: its flags and held command
        self.phase = Phase.STOPPING
        self.torque_raw = 0
        self.u = 0.0
        with contextlib.suppress(Exception):
            self._send_rpdo()
        for cw in (c.CW_SHUTDOWN, c.CW_DISABLE_VOLTAGE, None):
            self._pace(timer)
            with contextlib.suppress(Exception):
                self.begin_cycle(1, None, None)
                self.send_sync()
                self.collect(self.clock() + self.window)
            i = self._row
            if i >= 0 and self._got == self._got_all:
                self.records.statusword[i] = self._sample[pdomap.SW]
                self.records.y[i] = self.scaling.link_rad(self._sample[pdomap.Q2])
            if cw is None:
                with contextlib.suppress(Exception):
                    self._send(self._nmt_preop)
            else:
                self.controlword = cw
                with contextlib.suppress(Exception):
                    self._send_rpdo()
                self.send_heartbeat(self.clock())
            self._finish_row(i)
        self.phase = Phase.DONE

    def _pace(self, timer: PeriodicTimer | None) -> None:
        if timer is not None:
            try:
                timer.wait()
                return
            except Exception:  # noqa: BLE001 - fall back to a plain sleep
                pass
        time.sleep(self.wall_period)

    def counters(self) -> dict[str, int]:
        return {"missed": self.missed, "overruns": self.overruns, "skipped_periods": self.skipped,
                "bad_frames": self.bad_frames, "late_frames": self.late_frames, "send_failures": self.send_failures,
                "heartbeat_failures": self.heartbeat_failures}


@contextlib.contextmanager
def stop_on_signals(loop: ControlLoop, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """While inside, SIGINT/SIGTERM ask ``loop`` to stop (then the stop sequence runs); handlers restored after."""
    previous: dict[int, object] = {}

    def handler(signum: int, frame: object) -> None:
        loop.request_stop(f"stopped by {signal.Signals(signum).name}", signum)

    try:
        for s in signals:
            previous[s] = signal.signal(s, handler)
    except ValueError:  # not the main thread: leave the defaults
        pass
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)  # type: ignore[arg-type]


StepFactory = Callable[[RunConfig, str], ControlStep]
