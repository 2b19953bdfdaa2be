"""The watchdogs on each control sample, before the step runs on it (pure: no I/O, no allocation on the normal path).

In order: the drive's status (fault bit, Operation enabled), the soft position limits (``hil.position_limits``),
the following error against the reference the step tracks (``hil.max_following_error``; the error also feeds the
live status line), the torque actual against the command (:class:`~flexrt.master.torquewatch.TorqueWatch`). The
first that fires is the cycle's stop.
"""

from __future__ import annotations

from flexrt.config import RunConfig
from flexrt.master import limits, watchdogs
from flexrt.master.status import StatusLine
from flexrt.master.torquewatch import TorqueWatch
from flexrt.master.watchdogs import Stop
from flexrt.model.build import make_reference
from flexrt.model.scaling import Scaling


class ControlGuards:
    """The per-sample watchdogs of the loop driving ``cfg.drive``; :meth:`start` at control start (the reference
    then starts from the measured link angle, as the step's does)."""

    def __init__(self, cfg: RunConfig, scaling: Scaling, status: StatusLine) -> None:
        self.cfg = cfg
        self.node_id = cfg.drive.node_id
        self.position_limits = cfg.hil.position_limits
        self.max_following_error = cfg.hil.max_following_error
        self.reference = make_reference(cfg)
        self.status = status
        self.torque = TorqueWatch(cfg, scaling)

    def start(self, y0: float) -> None:
        """Control starts with the link measured at ``y0`` [rad]."""
        self.reference = make_reference(self.cfg, y0)

    def check(self, t: float, statusword: int, y: float, torque_actual_raw: int) -> Stop | None:
        """The sample of control time ``t`` [s]: statusword, link angle ``y`` [rad], torque actual [per-mille]."""
        stop = watchdogs.drive_status(self.node_id, statusword)
        if stop is not None:
            return stop
        stop = limits.position_limit(y, t, self.position_limits)
        if stop is not None:
            return stop
        e1 = y - self.reference(t)[0]
        self.status.add(e1)
        limit = self.max_following_error
        if limit is not None:
            stop = watchdogs.following_error(e1, t, limit)
            if stop is not None:
                return stop
        return self.torque.check(torque_actual_raw)
