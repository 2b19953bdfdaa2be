"""One control period on raw python-can frames: read -> update -> write, and its record row.

:class:`ControlCycle` runs one cycle in phases, so that a lockstep test can interleave a drive emulator by hand:

1. :meth:`~ControlCycle.begin` - the wake-up (lateness, skipped periods), the cycle's record row opened;
2. :meth:`~ControlCycle.read` - the frames left from earlier cycles (never this cycle's sample), SYNC, then the
   sample's TPDOs until a deadline (``supervision.deadline_fraction`` of the period);
3. :meth:`~ControlCycle.update` - the watchdogs on the sample, then the handshake or ``u = step(k, y)``;
4. :meth:`~ControlCycle.write` - RPDO1, the step's record, the row finished.

Each phase returns the stop it found (a :class:`~flexrt.master.cycle.watchdogs.Stop`, or None); the loop runs
``update`` only without one, and raises the stop :meth:`~ControlCycle.write` returns, after the row is finished.

Reading is :class:`~flexrt.master.cycle.inbox.Inbox`'s, writing :class:`~flexrt.master.cycle.outbox.Outbox`'s, the
handshake :class:`~flexrt.master.cycle.enabler.Enabler`'s, the checks of each sample
:mod:`~flexrt.master.cycle.guards`', every stop decision a :mod:`~flexrt.master.cycle.watchdogs` function's. Bad or late
frames, missed samples, overruns are counted. A watchdog's stop ends the cycle's work where it is found: no SYNC and no
RPDO1 after it (after K consecutive misses the held command still goes out). In :attr:`Phase.STOPPING` (the stop
sequence: :meth:`~ControlCycle.begin_stopping`, :meth:`~ControlCycle.stop_step`) no watchdog stops anything.

One concept, over 300 lines: the phases share one cycle's state (the open row, the command, the counters), and each
part they call is a module of its own already.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from enum import Enum

import can

from flexrt.config import RunConfig
from flexrt.master import pdomap
from flexrt.master.cycle import watchdogs
from flexrt.master.cycle.enabler import Enabler
from flexrt.master.cycle.guards import ControlGuards
from flexrt.master.cycle.inbox import Inbox
from flexrt.master.cycle.law import ControlLaw
from flexrt.master.cycle.outbox import Outbox
from flexrt.master.cycle.ownframes import OwnFrames
from flexrt.master.cycle.stamps import SampleStamps, stamp_mode
from flexrt.master.cycle.status import StatusLine
from flexrt.master.cycle.watchdogs import Stop
from flexrt.master.records import (
    FLAG_ENABLING,
    FLAG_LATE_FRAME,
    FLAG_MISSED,
    FLAG_OVERRUN,
    FLAG_STOPPING,
    CycleRecords,
    records_capacity,
)
from flexrt.model.scaling import Scaling
from flexrt.protocol import cia402 as c
from flexrt.rt.timer import Clock


class Phase(Enum):
    ENABLING = "enabling"
    CONTROL = "control"
    STOPPING = "stopping"
    DONE = "done"


class ControlCycle:
    """The cycle to drive ``cfg.drive`` on its own python-can Bus; see the module docstring for the phases.

    ``clock`` [s, monotonic] is injectable (lockstep tests). ``duration`` [s] of control after the enabling
    handshake; ``enable_timeout`` [s] per handshake step; ``heartbeat_timeout`` [s] without a drive heartbeat
    (None: off; default max(3 heartbeat periods, 0x1016 timeout)); ``max_send_failures`` failed transmits in
    consecutive cycles end the run; ``master_heartbeat`` (master node id, period [s]): the loop sends the master's
    heartbeat after a cycle's RPDO1 whenever a period has passed; ``status``: where the live status line goes
    (every ``hil.status_period``; None: nowhere).

    State: :attr:`phase`, :attr:`index` (cycles since the first SYNC), :attr:`k` (control sample), :attr:`u` [N m] and
    :attr:`torque_raw` [per-mille] last commanded, :attr:`controlword`, :attr:`records`, counters, :attr:`diverged_at`.
    """

    def __init__(self, cfg: RunConfig, bus: can.BusABC, step: ControlLaw, scaling: Scaling, *,
                 duration: float | None = None, clock: Clock = time.monotonic, records: CycleRecords | None = None,
                 enable_timeout: float = 2.0, heartbeat_timeout: float | None = -1.0,
                 max_send_failures: int = 3, master_heartbeat: tuple[int, float] | None = None,
                 echo: bool = True, status: Callable[[str], None] | None = None) -> None:
        d = cfg.drive
        self.cfg, self.bus, self.step, self.scaling, self.clock = cfg, bus, step, scaling, clock
        self.node_id = d.node_id
        self.period = cfg.period  # control period [s] (t_k = k T)
        self.wall_period = cfg.period * cfg.hil.time_scale  # cycle period on the wall clock [s]
        self.deadline_fraction = cfg.supervision.deadline_fraction
        self.window = self.deadline_fraction * self.wall_period
        self.duration = cfg.hil.duration if duration is None else duration
        self.n_control = max(1, round(self.duration / self.period))
        self.max_missed, self.enable_timeout = cfg.supervision.max_missed, enable_timeout
        self.enabler = Enabler(d.node_id, max(1, math.ceil(enable_timeout / self.wall_period)), enable_timeout)
        if heartbeat_timeout is not None and heartbeat_timeout < 0:
            heartbeat_timeout = max(3 * cfg.wall_ms(d.heartbeat_ms), cfg.wall_ms(d.heartbeat_timeout_ms)) / 1000.0
        self.heartbeat_timeout, self.max_send_failures = heartbeat_timeout, max_send_failures
        self.records = records or CycleRecords(records_capacity(cfg, self.duration, enable_timeout), cfg.period)
        self.status = StatusLine(cfg.hil.status_period, status)  # the live status line (``status``: print)
        own = OwnFrames(d.node_id)
        self.inbox = Inbox(bus, d.node_id, d.pdo_layout, clock, own=own, echo=echo)
        self._motor = pdomap.uses_motor(step, d.pdo_layout)  # the step is given the motor angle too
        self.outbox = Outbox(bus, d.node_id, master_heartbeat, own, clock)
        self.guards = ControlGuards(cfg, scaling, self.status)  # the checks of each sample, torque actual too
        self.stamps = SampleStamps(stamp_mode(cfg), cfg.period, cfg.hil.time_scale)  # each sample's instant
        self.intruded = False  # the stop was for another node on the loop's COB-IDs
        self.phase = Phase.ENABLING
        self.index = -1  # cycle index since the first SYNC
        self.k = -1  # control sample index
        self._k0_cycle = 0
        self.controlword, self.torque_raw, self.u = c.CW_DISABLE_VOLTAGE, 0, 0.0
        self._row = -1  # the open record row (-1: none, or the records are full)
        self._flags = 0  # this cycle's FLAG_* of the cycle itself (the inbox and the outbox keep theirs)
        self.sending = False  # update() set a command for write() to send
        self._finish = False  # the cycle's sample was the last of the run: done once it is written
        self._stepped = False  # the law ran this cycle: write() records it (its offset, start and end below)
        self._offset = self._t0 = self._t1 = 0.0
        self.missed = self.consecutive_missed = self.overruns = self.skipped = 0
        self.implausible = self.implausible_run = 0  # samples off the prediction (all, in a row), not used
        self.late_run = 0  # cycles of the present run of misses in which an earlier sample's frames came late
        self.diverged_at: float | None = None  # [s] control time at which the step diverged (run stopped)
        self.end_reason = ""

    # ------------------------------------------------------------------ begin, read -> update -> write

    def begin(self, expirations: int = 1, wake: float | None = None, deadline: float | None = None) -> None:
        """Start a cycle: ``expirations`` periods since the last one (> 1: overrun, skipped), wake vs deadline [s]."""
        self.index += expirations
        self.inbox.begin()
        self.outbox.begin()
        self.sending = self._finish = self._stepped = False
        control = self.phase is Phase.CONTROL
        self._row = self.records.open_row(
            self.index, self.index - self._k0_cycle if control else None,  # missed samples keep their k too
            (wake - deadline) * 1e6 if wake is not None and deadline is not None else None, expirations - 1)
        flags = 0
        if expirations > 1:
            self.overruns += 1
            self.skipped += expirations - 1
            flags = FLAG_OVERRUN
            if control:  # no SYNC for the skipped periods, but time passed under the held torque: coasted through
                for cycle in range(self.index - expirations + 1, self.index):
                    self.step.coast(cycle - self._k0_cycle)
        if self.phase is Phase.ENABLING:
            flags |= FLAG_ENABLING
        elif self.phase is Phase.STOPPING:
            flags |= FLAG_STOPPING
        self._flags = flags

    def read(self, until: float, deadline: float | None = None) -> Stop | None:
        """Read: the frames left from earlier cycles (EMCY, heartbeat count), the SYNC (not after a stop; the drive
        latches its encoders and applies the last RPDO1), then the sample's TPDOs until the absolute time ``until``
        [s]; ``deadline`` [s]: the period's. Returns the first stop (none in the stop sequence)."""
        stopping = self.phase is Phase.STOPPING
        stop = self.inbox.drain(stopping)
        if stop is None:
            error = self.outbox.sync()
            self.guards.sync_sent(self.torque_raw, self.outbox.sync_after, deadline)
            if error is not None:
                stop = self._transmit_failed(error)
        if stop is None:
            stop = self.inbox.collect(until, stopping)
            self.inbox.no_echo()  # a bus that echoes nothing: receive stamps only (noted)
        return None if stopping else stop

    def update(self) -> Stop | None:
        """Update on this cycle's sample: the watchdogs, then the handshake's controlword or ``u = step(k, y)`` (the
        step coasts without a sample). Sets the command :meth:`write` sends (:attr:`sending`); returns the stop."""
        stop = watchdogs.heartbeat_lost(self.node_id, self.clock() - self.inbox.last_heartbeat, self.heartbeat_timeout)
        if stop is not None:
            return stop
        i = self._row
        sample = self.inbox.sample
        if not sample.complete:
            return self._coast(i)
        values = sample.values
        sw, y = values[pdomap.SW], self.scaling.link_rad(values[pdomap.Q2])
        if i >= 0:
            self.records.put_raw_sample(i, values, self.scaling, sample.has_motor, sample.has_motor_velocity)
        refused = self.phase is Phase.CONTROL and self.guards.refusal(
            y, self.step.predicted_link(), self.consecutive_missed, self.implausible_run, self.inbox.suspect, values)
        if refused:  # off the prediction, or an earlier SYNC's late answer (master/cycle/guards.py)
            self.implausible, self.implausible_run = self.implausible + 1, self.implausible_run + 1
            self._flags |= refused
            return self._coast(i)  # not used: the step coasts, as for a missed sample
        self.consecutive_missed = self.implausible_run = self.late_run = 0
        if self.phase is Phase.ENABLING:
            stop = self._enable(sw, y)
            if stop is not None or self.phase is not Phase.CONTROL:
                return stop
        elif self.phase is Phase.STOPPING:
            self.sending = True
            return None
        return self._control(sw, y)

    def write(self, stop: Stop | None) -> Stop | None:
        """Write: RPDO1 with the command :meth:`update` set (none if it did not run or stopped before one), the
        control step's record, then the record row closed. Returns the cycle's stop (a failing transmit's, if
        that came first), for the loop to raise."""
        try:
            if self.sending:
                failed = self.send_rpdo()
                if failed is not None:
                    stop = failed
                elif self._stepped:
                    self._record_step()
            if stop is None and self._finish:
                self._complete()
        finally:
            self.close_row()
        if stop is not None:
            self.intruded = stop.intruder
        return stop

    # ------------------------------------------------------------------ update, per phase

    def _enable(self, statusword: int, y: float) -> Stop | None:
        """Enabling handshake: the next controlword with torque 0, or control starts in this cycle from ``y`` [rad]."""
        enabler = self.enabler
        stop = enabler.update(statusword, self.index)
        self.controlword = enabler.controlword
        if stop is not None:
            return stop
        if enabler.enabled:
            self.phase = Phase.CONTROL
            self._k0_cycle = self.index
            self.records.control_start_cycle = self.index
            self._flags &= ~FLAG_ENABLING
            self.step.reset(y)
            return None
        self.torque_raw = 0
        self.sending = True
        return None

    def _control(self, statusword: int, y: float) -> Stop | None:
        """``u = step(k, y)`` for RPDO1, behind the per-sample watchdogs (:mod:`flexrt.master.cycle.guards`)."""
        k = self.k = self.index - self._k0_cycle
        step = self.step
        stop = self.guards.check(k * self.period, statusword, y, self.inbox.sample.values[pdomap.TQ], step.xhat[1],
                                 step.reference_at(k)[0])
        if stop is not None:
            return stop
        offset = self.step.sample_offset = self.stamps.of_cycle(k, self.outbox, self.inbox)  # [s] off k T
        clock = self.clock
        t0 = clock()
        u = (self.step(k, y, motor=self.scaling.motor_rad(self.inbox.sample.values[pdomap.Q1])) if self._motor
             else self.step(k, y))  # the two-encoder observer: this sample's motor angle too (0x6064, same latch)
        t1 = clock()
        if self.step.diverged():
            return self._diverged(k)
        self.u = u
        self.torque_raw = int(self.scaling.torque_raw(u))
        self.sending = self._stepped = True
        self._offset, self._t0, self._t1 = offset, t0, t1
        return None

    def _record_step(self) -> None:
        """The control step's row once its RPDO1 went out: k, u, estimates, its compute time and the
        sample-to-command time; the run is done after its last sample (or when the records are nearly full)."""
        t2 = self.clock()
        k, rec, i = self.k, self.records, self._row
        if i >= 0:
            rec.put_step(i, k, self.u, self.step.xhat, self.step.dhat, self._offset)
            rec.compute_us[i] = (self._t1 - self._t0) * 1e6
            rec.sample_to_command_us[i] = (t2 - self.inbox.sample_time) * 1e6
        self._finish = k + 1 >= self.n_control or (i >= 0 and rec.n >= rec.capacity - 8)

    def _coast(self, i: int) -> Stop | None:
        """No complete sample by the deadline: in control the step coasts on its observer's prediction (no
        measurement) and its command is sent; otherwise the last command is repeated (feeds the drive's RPDO
        watchdog). K consecutive misses end the run, after the held command went out."""
        self.missed += 1
        self.consecutive_missed += 1
        self._flags |= FLAG_MISSED
        if self.inbox.flags & FLAG_LATE_FRAME:
            self.late_run += 1
        if self.phase is not Phase.STOPPING:
            stop = watchdogs.consecutive_misses(self.node_id, self.consecutive_missed, self.max_missed,
                                                self.implausible_run, self.late_run, self.deadline_fraction)
            if stop is not None:
                self.sending = True  # the held command still goes out
                return stop
        control = self.phase is Phase.CONTROL
        if control:
            k = self.k = self.index - self._k0_cycle
            u = self.step(k, None)
            if self.step.diverged():
                return self._diverged(k)
            self.u = u
            self.torque_raw = int(self.scaling.torque_raw(u))
            if i >= 0:
                self.records.put_step(i, k, u, self.step.xhat, self.step.dhat)
        self.sending = True
        self._finish = control and self.k + 1 >= self.n_control
        return None

    def _diverged(self, k: int) -> Stop:
        """The control step's output is unusable: no RPDO with it; the stop sequence sends torque 0."""
        self.diverged_at = k * self.period
        return watchdogs.diverged(k * self.period)

    def _complete(self) -> None:
        self.phase = Phase.STOPPING
        self.end_reason = "completed"

    # ------------------------------------------------------------------ the frames out, the row, the stop sequence

    def send_rpdo(self) -> Stop | None:
        """RPDO1 with the current controlword and torque; the transmit watchdog's stop if it failed."""
        error = self.outbox.rpdo(self.controlword, self.torque_raw)
        return None if error is None else self._transmit_failed(error)

    def _transmit_failed(self, error: can.CanError) -> Stop | None:
        if self.phase is Phase.STOPPING:
            return None
        return watchdogs.transmit_failing(self.outbox.consecutive_failures, self.max_send_failures, error)

    def close_row(self) -> None:
        """Finish the open record row - the one place that does, on every path (the cycle's end, a watchdog's stop,
        an exception, the stop sequence): controlword sent, flags, and the held command as ``u`` if no step ran."""
        i = self._row
        if i >= 0:
            self._row = -1
            self.records.put_stamps(i, self.outbox.sync_before, self.outbox.sync_after, self.inbox.sync_echo_at)
            self.records.finish_row(i, self.controlword, self._flags | self.inbox.flags | self.outbox.flags,
                                    self.scaling.torque_si(self.torque_raw))

    def begin_stopping(self, first_controlword: int | None) -> None:
        """The stop sequence starts: the interrupted cycle's row closed, torque 0 now (with ``first_controlword``
        if given, else the current one); never raises."""
        self.close_row()  # a cycle an exception interrupted: its flags and held command
        self.phase = Phase.STOPPING
        self.torque_raw = 0
        self.u = 0.0
        if first_controlword is not None:
            self.controlword = first_controlword
        with contextlib.suppress(Exception):
            self.send_rpdo()

    def stop_step(self, controlword: int | None) -> None:
        """One period of the stop sequence: SYNC and what the drive answers (its statusword and link angle
        recorded), then ``controlword`` with torque 0 (None: NMT pre-operational); never raises."""
        with contextlib.suppress(Exception):
            self.begin(1, None, None)
            self.read(self.clock() + self.window)
        i, sample = self._row, self.inbox.sample
        if i >= 0 and sample.complete:
            self.records.statusword[i] = sample.values[pdomap.SW]
            self.records.y[i] = self.scaling.link_rad(sample.values[pdomap.Q2])
        if controlword is None:
            with contextlib.suppress(Exception):
                self.outbox.nmt_pre_operational()
        else:
            self.controlword = controlword
            with contextlib.suppress(Exception):
                self.send_rpdo()
            self.outbox.heartbeat(self.clock())
        self.close_row()
