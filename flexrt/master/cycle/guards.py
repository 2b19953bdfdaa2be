"""The watchdogs on each control sample, before the step runs on it (pure: no I/O, no allocation on the normal path).

:meth:`ControlGuards.plausible` gates the sample itself first: a link angle off the observer's prediction by more than
``supervision.innovation_gate`` + ``supervision.innovation_growth`` n^2 (n: samples coasted just before) is not used;
the cycle coasts instead, for at most :data:`GATE_RUN` samples in a row; then the samples are taken with the gate open
for :data:`REACQUIRE` samples, and the observer re-acquires under the recovery torque bound (a coasting prediction
drifts off a plant that really is elsewhere). A sample whose SYNC went out later than ``supervision.max_sync_lateness``
after its deadline is refused the same way: the drive latched it off the k T grid the observer assumes, and at 6 rad/s a
474 us late SYNC made a 3 mrad innovation and a 0.25 N m step, then 0.56 N m; with ``sensing.timestamps`` the step uses
the sampling instant itself (:mod:`~flexrt.master.cycle.stamps`) and no sample is refused for it. Innovations on the
bench are ~0.1 mrad (p50) to 2 mrad (max) on a quiet host, up to ~11 mrad on a jittery one (a sample taken 0.6 ms late
at 8 rad/s; 20 mrad by default is above both); an encoder glitch is far beyond, and would kick the command. A **frozen
encoder** (the same count for ``supervision.frozen_samples`` samples in a row while the observer has the arm moving
faster than ``supervision.frozen_speed``: at 2^17 counts/rev, 0.5 rad/s is 10 counts per ms) is a stop. Then, in order:
the drive's status (fault bit, Operation enabled), the soft position limits (``supervision.position_limits``), the
following error against the reference the step tracks (``supervision.max_following_error``, against the step's own
reference of the sample, :meth:`~flexrt.master.cycle.law.ControlLaw.reference_at`; the error also feeds the live
status line), the torque actual against the command (:class:`~flexrt.master.cycle.torquewatch.TorqueWatch`). The
first that fires is the cycle's stop.
"""

from __future__ import annotations

import math

from flexrt.config import RunConfig
from flexrt.master import pdomap
from flexrt.master.cycle import watchdogs
from flexrt.master.cycle.stamps import stamp_mode
from flexrt.master.cycle.status import StatusLine
from flexrt.master.cycle.torquewatch import TorqueWatch
from flexrt.master.cycle.watchdogs import Stop
from flexrt.master.records import FLAG_IMPLAUSIBLE, FLAG_LATE_FRAME
from flexrt.model.scaling import Scaling

GATE_RUN = 2  # samples refused in a row at most, then taken ...
REACQUIRE = 50  # ... with the gate open for this many samples: the observer re-acquires (under the recovery bound)


class ControlGuards:
    """The per-sample watchdogs of the loop driving ``cfg.drive``."""

    def __init__(self, cfg: RunConfig, scaling: Scaling, status: StatusLine) -> None:
        self.cfg = cfg
        self.node_id = cfg.drive.node_id
        self.position_limits = cfg.supervision.position_limits
        self.max_following_error = cfg.supervision.max_following_error
        self.status = status
        self.torque = TorqueWatch(cfg, scaling)
        self.gate = cfg.supervision.innovation_gate  # [rad]
        self.growth = cfg.supervision.innovation_growth  # [rad per coasted sample^2]
        self.frozen_samples = cfg.supervision.frozen_samples
        self.frozen_speed = cfg.supervision.frozen_speed  # [rad/s]
        self._last_y = float("nan")
        self._same = 0  # samples in a row with the same link count
        self._open = 0  # samples left with the gate open (re-acquiring)
        # [s of plant time]; none for the emulator on its sync clock, whose plant moves by whole periods of the
        # master's grid: it latches on the grid however late the SYNC (a real drive latches at reception)
        # nor with time-stamped samples (sensing.timestamps): the step refers each sample to its grid instant
        stamped = stamp_mode(cfg) != "none"
        self.max_off_grid = math.inf if cfg.emulator.clock == "sync" or stamped else cfg.supervision.max_sync_lateness
        self.time_scale = cfg.hil.time_scale
        self.off_grid = 0.0  # [s of plant time] how late after its deadline this cycle's SYNC went out
        self.refused_off_grid = 0
        self.refused_stale = 0  # samples refused as an earlier SYNC's late answer (:meth:`refusal`)

    def sync_sent(self, torque_raw: int, now: float, deadline: float | None) -> None:
        """This cycle's SYNC went out at ``now`` [s, loop clock], its period's ``deadline`` [s] (None: unknown), with
        ``torque_raw`` the last RPDO1's torque [per-mille]."""
        self.torque.sync_sent(torque_raw)
        self.off_grid = (now - deadline) / self.time_scale if deadline is not None else 0.0

    def refusal(self, y: float, predicted: float, coasted: int, refused: int, suspect: bool,
                values: list[int]) -> int:
        """0 if the control sample (link angle ``y`` [rad], the TPDO ``values``) is used, else the record flag it
        is refused with: ``FLAG_LATE_FRAME`` after a cycle whose sample never came (``suspect``) when its torque
        actual is exactly an earlier SYNC's torque and not this one's (:meth:`TorqueWatch.answers_older_sync`:
        a lagging drive's answer to an earlier SYNC, landed after this SYNC's echo); ``FLAG_IMPLAUSIBLE`` off the
        prediction (:meth:`plausible`). Both count as refusals in a row, so neither can refuse for ever."""
        if suspect and refused < GATE_RUN and self.torque.answers_older_sync(values[pdomap.TQ]):
            self.refused_stale += 1
            return FLAG_LATE_FRAME
        return 0 if self.plausible(y, predicted, coasted, refused) else FLAG_IMPLAUSIBLE

    def plausible(self, y: float, predicted: float, coasted: int, refused: int) -> bool:
        """The link angle ``y`` [rad] against the step's prediction ``predicted`` [rad] (NaN: not gated) after
        ``coasted`` samples without a measurement, ``refused`` of them by this gate: within the gate (which widens
        with the prediction's age), or taken anyway after :data:`GATE_RUN` refusals."""
        if predicted != predicted:  # NaN: a step without an observer (nothing to gate for)
            return True
        if self.off_grid > self.max_off_grid and refused < GATE_RUN:  # latched off the grid: never used
            self.refused_off_grid += 1
            return False
        if self._open:
            self._open -= 1
            return True
        if refused >= GATE_RUN:
            self._open = REACQUIRE
            return True
        return not abs(y - predicted) > self.gate + self.growth * coasted * coasted

    def frozen(self, t: float, y: float, speed: float) -> Stop | None:
        """The link count ``y`` [rad] against the last one, the observer's link speed ``speed`` [rad/s]."""
        self._same = self._same + 1 if y == self._last_y and abs(speed) > self.frozen_speed else 0
        self._last_y = y
        if self._same + 1 < self.frozen_samples:
            return None
        return Stop(f"link encoder frozen at t = {t:.3f} s: the same count for {self._same + 1} samples while the "
                    f"observer has the arm moving at {speed:+.2f} rad/s (supervision.frozen_samples, "
                    f"supervision.frozen_speed)")

    def check(self, t: float, statusword: int, y: float, torque_actual_raw: int, speed: float,
              x1d: float) -> Stop | None:
        """The sample of control time ``t`` [s]: statusword, link angle ``y`` [rad], torque actual [per-mille];
        ``speed`` [rad/s]: the observer's link speed; ``x1d`` [rad]: the reference the step tracks there."""
        stop = watchdogs.drive_status(self.node_id, statusword)
        if stop is not None:
            return stop
        stop = self.frozen(t, y, speed)
        if stop is not None:
            return stop
        stop = watchdogs.position_limit(y, t, self.position_limits)
        if stop is not None:
            return stop
        e1 = y - x1d
        self.status.add(e1)
        limit = self.max_following_error
        if limit is not None:
            stop = watchdogs.following_error(e1, t, limit)
            if stop is not None:
                return stop
        return self.torque.check(torque_actual_raw)
