"""The fixed-rate control loop: cycles from a periodic timer until done, and always a safe stop.

:class:`ControlLoop` runs :class:`~flexrt.master.cycle.phases.ControlCycle`'s phases (SYNC -> TPDOs -> control step ->
RPDO1) once per timer period until the duration is done, a stop is requested (:meth:`ControlLoop.request_stop`,
:func:`stop_on_signals`) or a watchdog fires, and on every exit path ends with :meth:`ControlLoop.stop_sequence`:
torque 0, controlword 0x06 then 0x00, NMT pre-operational, SYNC stopped. Like ros2_control's controller manager it
never catches up on a late wake-up: the periods the timer skipped are counted and coasted through, not sent.

The modules of the cycle, one concept each: :mod:`~flexrt.master.cycle.phases` (one period: read -> update -> write, the
record row), :mod:`~flexrt.master.cycle.inbox` (frames in), :mod:`~flexrt.master.cycle.sample` (the sample assembler),
:mod:`~flexrt.master.cycle.enabler` (the CiA 402 enabling handshake), :mod:`~flexrt.master.cycle.watchdogs` (stop
decisions), :mod:`~flexrt.master.cycle.outbox` (frames out), :mod:`~flexrt.master.records` (the per-cycle rows),
:mod:`~flexrt.master.pdomap` (which TPDOs make a sample, ``drive.pdo_layout``).
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass

from flexrt.master import pdomap
from flexrt.master.cycle.inbox import loop_filters
from flexrt.master.cycle.law import ControlLaw, StepFactory
from flexrt.master.cycle.phases import ControlCycle, Phase
from flexrt.master.records import records_capacity
from flexrt.protocol import cia402 as c
from flexrt.rt.sighandlers import begin_exit, handling
from flexrt.rt.timer import PeriodicTimer

__all__ = ["ControlLoop", "ControlLaw", "LoopResult", "Phase", "StepFactory", "loop_filters", "records_capacity",
           "stop_on_signals"]


@dataclass
class LoopResult:
    """How :meth:`ControlLoop.run` ended: ``completed`` (the whole duration) or ``reason``."""

    completed: bool
    reason: str
    signal: int | None = None


class ControlLoop(ControlCycle):
    """The control cycle (constructor and phases: :class:`~flexrt.master.cycle.phases.ControlCycle`) with its run, its
    stop sequence and its counters."""

    _stop_request: str | None = None
    _stop_signal: int | None = None

    @property
    def enable_cycles(self) -> int:
        """Cycles each handshake step may wait for its confirmation."""
        return self.enabler.timeout_cycles

    @enable_cycles.setter
    def enable_cycles(self, cycles: int) -> None:
        self.enabler.timeout_cycles = cycles

    bad_frames = property(lambda self: self.inbox.bad_frames, doc="Frames with a wrong DLC or unexpected kind.")
    late_frames = property(lambda self: self.inbox.late_frames, doc="TPDOs of an earlier cycle (not used).")
    send_failures = property(lambda self: self.outbox.send_failures, doc="Failed transmits (SYNC, RPDO1, NMT).")
    heartbeat_failures = property(lambda self: self.outbox.heartbeat_failures, doc="Failed master heartbeats.")

    def send_heartbeat(self, now: float) -> None:
        """The master heartbeat, if one is due at ``now`` [s, loop clock]; never raises (the drive watches it)."""
        self.outbox.heartbeat(now)

    def request_stop(self, reason: str, signum: int | None = None) -> None:
        """Ask the running loop to stop at the next cycle (safe from signal handlers)."""
        self._stop_request = reason
        self._stop_signal = signum

    def run(self, timer: PeriodicTimer, first_deadline: float | None = None) -> LoopResult:
        """Cycle until the duration is done, a stop is requested or a watchdog fires; always stop safely.

        Watchdog stops re-raise their SafetyStop / BringUpError after the stop sequence.
        """
        now = self.inbox.last_heartbeat = self.clock()
        self.outbox.heartbeat(now)  # at once: the bring-up's heartbeat thread has just stopped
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
                self.send_sync(deadline)
                self.collect(deadline + window)
                self.command()
                now = self.clock()
                self.outbox.heartbeat(now)
                self.status.due(now, max(self.k, 0) * self.period, self.missed, self.late_frames)
                self.records.stream(self.clock())  # flight recorder: finished rows to disk every ~50 ms, after RPDO1
        except BaseException as e:
            self.end_reason = str(e) or type(e).__name__
            raise
        finally:
            self.stop_sequence(timer)
        return LoopResult(self.end_reason == "completed", self.end_reason, self._stop_signal)

    def stop_steps(self) -> tuple[int | None, ...]:
        """The stop sequence after torque 0, one SYNC period each: controlwords, None for NMT pre-operational.

        Normally shutdown (0x06), disable voltage (0x00), then NMT. Against an intruder on the loop's COB-IDs the
        sequence must win at once: quick stop (0x02), then NMT pre-operational, after which the drive takes no
        RPDO from anyone (its 0x6007 reaction to leaving operational follows)."""
        if self.intruded:
            return (c.CW_QUICK_STOP, None)
        return (c.CW_SHUTDOWN, c.CW_DISABLE_VOLTAGE, None)

    def stop_sequence(self, timer: PeriodicTimer | None = None) -> None:
        """Torque 0 now; then, one SYNC period each, controlword 0x06, 0x00, NMT pre-operational; SYNC ends.
        Against an intruder (:meth:`stop_steps`): torque 0 with quick stop now, then NMT at once.

        Never raises (a dead bus only makes the sends fail); the cycles are recorded with FLAG_STOPPING. Each
        command is followed by a SYNC, since the drive applies RPDO1 values at SYNC.
        """
        self._close_row()  # a cycle an exception interrupted: its flags and held command
        self._pending = None
        self.phase = Phase.STOPPING
        self.torque_raw = 0
        self.u = 0.0
        steps = self.stop_steps()
        if self.intruded:
            self.controlword, steps = steps[0] or self.controlword, steps[1:]
        with contextlib.suppress(Exception):
            self._write()
        sample = self.inbox.sample
        for cw in steps:
            self._pace(timer)
            with contextlib.suppress(Exception):
                self.begin_cycle(1, None, None)
                self.send_sync()
                self.collect(self.clock() + self.window)
            i = self._row
            if i >= 0 and sample.complete:
                self.records.statusword[i] = sample.values[pdomap.SW]
                self.records.y[i] = self.scaling.link_rad(sample.values[pdomap.Q2])
            if cw is None:
                with contextlib.suppress(Exception):
                    self.outbox.nmt_pre_operational()
            else:
                self.controlword = cw
                with contextlib.suppress(Exception):
                    self._write()
                self.outbox.heartbeat(self.clock())
            self._close_row()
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
        """The run's event counts (timing.json ``counters``)."""
        return {"missed": self.missed, "overruns": self.overruns, "skipped_periods": self.skipped,
                "bad_frames": self.bad_frames, "late_frames": self.late_frames, "send_failures": self.send_failures,
                "heartbeat_failures": self.heartbeat_failures}


@contextlib.contextmanager
def stop_on_signals(loop: ControlLoop, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
                    ) -> Iterator[None]:
    """While inside, SIGINT/SIGTERM/SIGHUP ask ``loop`` to stop (then the stop sequence runs, at the next turn of
    the loop: within a period); handlers restored after."""
    def handler(signum: int, frame: object) -> None:
        if begin_exit():  # the first: the process's exit path begins here (a repeat: the stop is under way)
            loop.request_stop(f"stopped by {signal.Signals(signum).name}", signum)

    with handling(handler, signals):
        yield
