"""The master's SYNC period grid, recovered from SYNC arrival times (the emulator's ``sync`` clock)."""

from __future__ import annotations

import math


class SyncGrid:
    """The master's period grid, seen through SYNC arrival times: how many periods each SYNC moves on (sync clock).

    A master on absolute deadlines sends SYNC j at ``origin + j * wall_period + lateness``, its wake-up lateness
    being below one period (later than that and its timer counts the period as skipped: no SYNC for it). So the
    lower envelope of ``time - j * wall_period`` over the SYNCs seen is the grid's origin, and a SYNC belongs to
    period ``floor((time - origin) / wall_period)``: one period more than the last SYNC, or more when the master
    skipped some. A SYNC earlier on the grid than any before still moves on one period (and lowers the envelope).
    A gap longer than ``restart_periods`` (the stream stopped; the drive's SYNC watchdog has acted) restarts the
    grid at that SYNC.
    """

    SLACK = 1e-3  # [periods] of float rounding allowed below the envelope (lockstep clocks sit exactly on it)

    def __init__(self, wall_period: float, restart_periods: int) -> None:
        self.wall_period = wall_period
        self.restart_periods = restart_periods
        self._origin: float | None = None
        self._j = 0
        self._last = 0.0

    def periods(self, now: float) -> int:
        """Periods from the previous SYNC to this one, at drive time ``now`` [s] (1 for the first)."""
        origin, wp = self._origin, self.wall_period
        if origin is None or now - self._last > self.restart_periods * wp:
            self._origin, self._j, self._last = now, 0, now
            return 1
        j = max(self._j + 1, math.floor((now - origin) / wp + self.SLACK))
        self._origin = min(origin, now - j * wp)
        n = j - self._j
        self._j, self._last = j, now
        return n
