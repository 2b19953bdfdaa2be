"""The torque-actual plausibility watchdog: the drive reports, in each sample, the torque it took on at that SYNC.

A CiA 402 drive applies the RPDO1 received before a SYNC at that SYNC (its target torque clamped to +-0x6072), and
its torque actual (0x6077) in the SYNC's TPDO reports it: measured on a real drive, so within a band. Off by more
than ``supervision.torque_actual_band`` in ``supervision.torque_actual_cycles`` control cycles in a row is a stop
(:func:`~flexrt.master.cycle.watchdogs.torque_mismatch`): another node commanding the drive, a drive limiting or not
following - or a sample that is not this SYNC's (it reports an older command).
"""

from __future__ import annotations

from flexrt.config import RunConfig
from flexrt.master.cycle import watchdogs
from flexrt.master.cycle.watchdogs import Stop
from flexrt.model.scaling import Scaling

OLDER = 4  # earlier SYNCs' torques kept: a late answer older than this is not told (the innovation gate sees it)


class TorqueWatch:
    """Per cycle: :meth:`sync_sent` with the torque of the last RPDO1 before this SYNC [per-mille], then
    :meth:`check` with the sample's torque actual [per-mille]. :attr:`mismatches`: cycles in a row off the band."""

    def __init__(self, cfg: RunConfig, scaling: Scaling) -> None:
        self.band = cfg.supervision.torque_actual_band  # [N m]
        self.cycles = cfg.supervision.torque_actual_cycles
        self.scaling = scaling
        self.max_raw = abs(cfg.drive.max_torque_permille)  # the drive clamps its target torque to +-0x6072
        self.mismatches = 0
        self._followed = 0  # [per-mille] what the drive takes on at this SYNC
        self._older = [0] * OLDER  # [per-mille] what it took on at the OLDER SYNCs before, newest first

    def sync_sent(self, torque_raw: int) -> None:
        """This cycle's SYNC goes out with ``torque_raw`` [per-mille] the last RPDO1's torque."""
        older, lim = self._older, self.max_raw
        for j in range(OLDER - 1, 0, -1):  # fixed size: no allocation in the cycle
            older[j] = older[j - 1]
        older[0] = min(max(self._followed, -lim), lim)  # as the drive took it on (clamped to 0x6072)
        self._followed = torque_raw

    def answers_older_sync(self, actual_raw: int) -> bool:
        """The torque actual [per-mille] is not this SYNC's torque but exactly one an earlier SYNC took on: the
        sample answers an earlier SYNC (a drive or bus that lagged, its answer landing after this SYNC's echo).

        Asked only after a cycle whose sample never came (:attr:`~flexrt.master.cycle.inbox.Inbox.suspect`), where such
        a late answer can pass for this SYNC's: measured, 2 such samples in five loaded 20 s benches, 1 and 3
        periods old, each with its SYNC's exact older torque. A drive whose 0x6077 is a measured torque matches an
        older command exactly by chance only, and then costs one coasted sample."""
        lim = self.max_raw
        return actual_raw != min(max(self._followed, -lim), lim) and actual_raw in self._older

    def check(self, actual_raw: int) -> Stop | None:
        """The sample's torque actual ``actual_raw`` [per-mille] against what the drive took on at this SYNC."""
        lim = self.max_raw
        expected = min(max(self._followed, -lim), lim)
        actual, target = self.scaling.torque_si(actual_raw), self.scaling.torque_si(expected)
        if abs(actual - target) <= self.band:
            self.mismatches = 0
            return None
        self.mismatches += 1
        return watchdogs.torque_mismatch(self.mismatches, self.cycles, actual, target, self.band)
