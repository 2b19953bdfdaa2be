"""The fixed-rate control loop: cycles from a periodic timer until done, and always a safe stop.

:class:`ControlLoop` holds one :class:`~flexrt.master.cycle.phases.ControlCycle` and runs its phases (begin, read: SYNC
and TPDOs, update: the control step, write: RPDO1) once per timer period until the duration is done, a stop is requested
(:meth:`ControlLoop.request_stop`, :func:`stop_on_signals`) or a watchdog fires, and on every exit path ends with
:meth:`ControlLoop.stop_sequence`: torque 0, controlword 0x06 then 0x00, NMT pre-operational, SYNC stopped. Like
ros2_control's controller manager it never catches up on a late wake-up: the periods the timer skipped are counted and
coasted through, not sent.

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
from typing import Any

import can

from flexrt.config import RunConfig
from flexrt.master.cycle.inbox import loop_filters
from flexrt.master.cycle.law import ControlLaw, StepFactory
from flexrt.master.cycle.phases import ControlCycle, Phase
from flexrt.master.records import records_capacity
from flexrt.model.scaling import Scaling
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


class ControlLoop:
    """The fixed-rate loop around one :class:`~flexrt.master.cycle.phases.ControlCycle` (:attr:`cycle`, built from
    the same arguments): its run, its stop sequence and the run's counters."""

    def __init__(self, cfg: RunConfig, bus: can.BusABC, step: ControlLaw, scaling: Scaling, **cycle_kw: Any) -> None:
        self.cycle = ControlCycle(cfg, bus, step, scaling, **cycle_kw)
        self._stop_request: str | None = None
        self._stop_signal: int | None = None

    # ------------------------------------------------------------------ what the run reports

    records = property(lambda self: self.cycle.records, doc="The per-cycle records (flexrt.master.records).")
    phase = property(lambda self: self.cycle.phase, doc="Enabling, control, stopping, done.")
    k = property(lambda self: self.cycle.k, doc="The last control sample's index.")
    controlword = property(lambda self: self.cycle.controlword, doc="The last controlword sent.")
    missed = property(lambda self: self.cycle.missed, doc="Cycles without a usable sample.")
    overruns = property(lambda self: self.cycle.overruns, doc="Wake-ups more than a period late.")
    skipped = property(lambda self: self.cycle.skipped, doc="Periods skipped by those wake-ups.")
    implausible = property(lambda self: self.cycle.implausible, doc="Samples refused by the innovation gate.")
    diverged_at = property(lambda self: self.cycle.diverged_at, doc="[s] control time the step diverged (None).")
    intruded = property(lambda self: self.cycle.intruded, doc="The stop was for another node on the loop's COB-IDs.")
    end_reason = property(lambda self: self.cycle.end_reason, doc="Why the run ended ('completed', a stop, ...).")
    bad_frames = property(lambda self: self.cycle.inbox.bad_frames, doc="Frames with a wrong DLC or unexpected kind.")
    late_frames = property(lambda self: self.cycle.inbox.late_frames, doc="TPDOs of an earlier cycle (not used).")
    send_failures = property(lambda self: self.cycle.outbox.send_failures, doc="Failed transmits (SYNC, RPDO1, NMT).")
    heartbeat_failures = property(lambda self: self.cycle.outbox.heartbeat_failures, doc="Failed master heartbeats.")

    @property
    def enable_cycles(self) -> int:
        """Cycles each handshake step may wait for its confirmation."""
        return self.cycle.enabler.timeout_cycles

    @enable_cycles.setter
    def enable_cycles(self, cycles: int) -> None:
        self.cycle.enabler.timeout_cycles = cycles

    def counters(self) -> dict[str, int]:
        """The run's event counts (timing.json ``counters``)."""
        return {"missed": self.missed, "overruns": self.overruns, "skipped_periods": self.skipped,
                "bad_frames": self.bad_frames, "late_frames": self.late_frames, "send_failures": self.send_failures,
                "heartbeat_failures": self.heartbeat_failures}

    # ------------------------------------------------------------------ the run

    def send_heartbeat(self, now: float) -> None:
        """The master heartbeat, if one is due at ``now`` [s, loop clock]; never raises (the drive watches it)."""
        self.cycle.outbox.heartbeat(now)

    def request_stop(self, reason: str, signum: int | None = None) -> None:
        """Ask the running loop to stop at the next cycle (safe from signal handlers)."""
        self._stop_request = reason
        self._stop_signal = signum

    def run(self, timer: PeriodicTimer, first_deadline: float | None = None) -> LoopResult:
        """Cycle until the duration is done, a stop is requested or a watchdog fires; always stop safely.

        Each period: begin, read, update (unless read found a stop), write; a stop is raised after its row is
        finished. Watchdog stops re-raise their SafetyStop / BringUpError after the stop sequence.
        """
        cy = self.cycle
        clock, outbox, window = cy.clock, cy.outbox, cy.window
        now = cy.inbox.last_heartbeat = clock()
        outbox.heartbeat(now)  # at once: the bring-up's heartbeat thread has just stopped
        timer.start(first_deadline)
        try:
            while cy.phase is Phase.ENABLING or cy.phase is Phase.CONTROL:
                if self._stop_request is not None:
                    cy.end_reason = self._stop_request
                    break
                expirations = timer.wait()
                deadline = timer.deadline
                cy.begin(expirations, clock(), deadline)
                stop = cy.read(deadline + window, deadline)
                if stop is None:
                    stop = cy.update()
                stop = cy.write(stop)
                if stop is not None:
                    raise stop.exception()
                now = clock()
                outbox.heartbeat(now)
                cy.status.due(now, max(cy.k, 0) * cy.period, cy.missed, cy.inbox.late_frames)
                cy.records.stream(clock())  # flight recorder: finished rows to disk every ~50 ms, after RPDO1
        except BaseException as e:
            cy.end_reason = str(e) or type(e).__name__
            raise
        finally:
            self.stop_sequence(timer)
        return LoopResult(cy.end_reason == "completed", cy.end_reason, self._stop_signal)

    def stop_steps(self) -> tuple[int | None, ...]:
        """The stop sequence after torque 0, one SYNC period each: controlwords, None for NMT pre-operational.

        Normally shutdown (0x06), disable voltage (0x00), then NMT. Against an intruder on the loop's COB-IDs the
        sequence must win at once: quick stop (0x02), then NMT pre-operational, after which the drive takes no
        RPDO from anyone (its 0x6007 reaction to leaving operational follows)."""
        if self.cycle.intruded:
            return (c.CW_QUICK_STOP, None)
        return (c.CW_SHUTDOWN, c.CW_DISABLE_VOLTAGE, None)

    def stop_sequence(self, timer: PeriodicTimer | None = None) -> None:
        """Torque 0 now; then, one SYNC period each, controlword 0x06, 0x00, NMT pre-operational; SYNC ends.
        Against an intruder (:meth:`stop_steps`): torque 0 with quick stop now, then NMT at once.

        Never raises (a dead bus only makes the sends fail); the cycles are recorded with FLAG_STOPPING. Each
        command is followed by a SYNC, since the drive applies RPDO1 values at SYNC.
        """
        cy = self.cycle
        steps = self.stop_steps()
        first = None
        if cy.intruded:
            first, steps = steps[0], steps[1:]
        cy.begin_stopping(first)
        for cw in steps:
            self._pace(timer)
            cy.stop_step(cw)
        cy.phase = Phase.DONE

    def _pace(self, timer: PeriodicTimer | None) -> None:
        if timer is not None:
            try:
                timer.wait()
                return
            except Exception:  # noqa: BLE001 - fall back to a plain sleep
                pass
        time.sleep(self.cycle.wall_period)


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
