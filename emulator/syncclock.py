"""When the drive's plant moves: the step of each SYNC, the catch-up between SYNCs, the SYNC watchdog, the latch.

Two plant clocks (``emulator.clock``):

``sync``
    Each SYNC advances the plant by whole periods ``period`` [s]: one, or as many as the master's SYNC grid
    passed since the previous SYNC (a master that overran skipped periods without SYNC, see
    :class:`~emulator.syncgrid.SyncGrid`). Plant time stays ``k * period`` at control sample k, bit for bit as
    the offline simulation indexes its samples.
``wall``
    Each SYNC advances the plant by the drive time elapsed: once the brake is released, up to the SYNC's time
    measured from the releasing SYNC (absolute, so plant time never drifts from the controller's); before that,
    the time since the last update, or the spacing of the frames' receive stamps when it agrees with it within
    a quarter period. Between SYNCs the plant keeps moving (:meth:`SyncClock.catch_up`).

Times are on the drive's clock [s] (the ``now`` the node is given); ``wall_period`` is the SYNC spacing on that
clock (``period * hil.time_scale``). No single advance exceeds :data:`MAX_STEP`.
"""

from __future__ import annotations

import time

from emulator.axis import Axis
from emulator.counters import DriveCounters
from emulator.syncgrid import SyncGrid
from flexrt.config import JitterConfig
from flexrt.model.jitter import Jitter

CATCH_UP_PERIODS = 3  # without SYNC for this long, the node keeps the torque ramp (and a wall-clock plant) going
MAX_STEP = 1.0  # [s] longest single plant advance (a suspended process does not stall the node for minutes)
MAX_STAMP_AGE = 0.5  # [s] a receive stamp older than this is not trusted for the latch time
WATCHDOG_SLACK = 20e-6  # [s] past the watchdog's due time: the receive loop wakes to find it expired


class SyncClock:
    """The plant step of each SYNC and the SYNC watchdog of one node.

    mode: ``"sync"`` or ``"wall"``; period: control period [s]; wall_period: SYNC spacing on the drive clock [s];
    timeout_periods: SYNC watchdog (``emulator.sync_timeout_periods``); stamped: the node runs on the process's
    real clock (``time.monotonic``), so frame receive stamps (``time.time()``) can be related to it;
    reply_deadline: a SYNC got to later than this fraction of ``wall_period`` after it arrived is not answered;
    latch_delay: an extra delay from a SYNC's reception to the latch (``emulator.latch_delay``; stamped clocks only).
    """

    def __init__(self, mode: str, period: float, wall_period: float, timeout_periods: int,
                 stamped: bool = False, reply_deadline: float = 0.5, latch_delay: JitterConfig | None = None) -> None:
        self.mode = mode
        self._deadline_fraction = reply_deadline
        self.reply_deadline = reply_deadline * wall_period  # [s]
        self.period = period
        self.wall_period = wall_period
        self._control = (period, wall_period)  # the control period and its SYNC spacing (0x60C2 may set another)
        self.timeout_periods = timeout_periods
        self.stamped = stamped
        self.latch_delay = Jitter(latch_delay or JitterConfig(), delay=True)
        self.last_update = 0.0  # drive time the plant / torque stage was last brought up to [s]
        self.t0: float | None = None  # drive time of the SYNC that released the brake [s]
        self._last_stamp: float | None = None
        self._grid = SyncGrid(wall_period, timeout_periods)
        self._seen_at = 0.0  # drive time of the last SYNC (or of start / enable) [s]
        self.arrived = 0.0  # drive time the last SYNC reached the bus [s]
        self._alarm = False

    def follow(self, cycle: float | None) -> None:
        """The drive's SYNC cycle [s] from its 0x60C2 (None: the control period): the plant step per period, the
        grid (restarted at the next SYNC), the watchdog and the reply deadline follow it, times ``hil.time_scale``."""
        control, wall = self._control
        if cycle is not None and abs(cycle - control) > 1e-9 * control:
            control, wall = cycle, cycle * wall / control
        if control != self.period:  # the control period exactly (k T on the sync clock), or the new cycle
            self.period, self.wall_period = control, wall
            self.reply_deadline = self._deadline_fraction * wall
            self._grid = SyncGrid(wall, self.timeout_periods)

    @property
    def plant_runs_between_syncs(self) -> bool:
        """The wall clock: :meth:`catch_up` time moves the plant too (the sync clock moves it only on SYNC)."""
        return self.mode == "wall"

    def start(self, now: float) -> None:
        """Power-on at ``now``: the watchdog and the catch-up count from here."""
        self.last_update = self._seen_at = now

    def latched_at(self, stamp: float, now: float) -> float:
        """When the SYNC reached the bus, on the drive clock: a drive latches its encoders on SYNC reception,
        not when its firmware gets to the frame. ``stamp`` is the frame's receive stamp (socketcan: the kernel's;
        loopback hub: the hub's; both on ``time.time()``), moved onto the drive clock by its age. Without
        ``stamped`` (an injected clock, unrelated to the stamps) and for implausible ages: ``now``. Plus the latch
        delay, if any: the drive's own jitter (its TPDOs still leave when the SYNC is handled, up to it early)."""
        if not self.stamped:
            return now
        age = time.time() - stamp
        return (now - age if 0.0 < age < MAX_STAMP_AGE else now) + self.latch_delay.next()

    def too_late(self, now: float, newer: bool, counters: DriveCounters) -> bool:
        """The last SYNC, which reached the bus at drive time :attr:`arrived`, about to be answered at ``now`` [s];
        ``newer``: the next SYNC already waiting. True (counted in ``unanswered_syncs``) if so, or if ``now`` is
        beyond the reply deadline: the answer would reach the master after its deadline or after the next SYNC,
        where it would pass for that SYNC's. A real drive, which samples in hard real time, never answers a backlog
        of SYNCs after a stall; it drops them. The plant and the torque still step on it (physical time passed).
        (Counted from the SYNC's slot on the master's grid instead, the deadline was stricter for a late SYNC, but a
        SYNC the master sent more than a period late shifted the grid by a period and every answer after it was
        dropped: measured, docs/design.md.)"""
        if now - self.arrived <= self.reply_deadline and not newer:
            return False
        counters.unanswered_syncs += 1
        return True

    def on_sync(self, stamp: float, now: float, axis: Axis) -> float:
        """A SYNC at drive time ``now`` (its receive stamp ``stamp``): the plant step it brings [s], in [0,
        MAX_STEP]; the watchdog is re-armed and the catch-up counts from ``now``."""
        dt = self._step(stamp, now, axis)
        self.last_update = self._seen_at = self.arrived = now
        self._alarm = False
        return dt

    def _step(self, stamp: float, now: float, axis: Axis) -> float:
        if self.mode == "sync":
            return self._grid.periods(now) * self.period
        if axis.released and self.t0 is not None:
            return min(max(now - self.t0 - axis.t, 0.0), MAX_STEP)
        local = now - self.last_update
        prev = self._last_stamp
        self._last_stamp = stamp if stamp > 0.0 else None
        dt = local
        if prev is not None and stamp > prev and abs((stamp - prev) - local) < 0.25 * self.period:
            dt = stamp - prev
        return min(max(dt, 0.0), MAX_STEP)

    def released(self, now: float) -> None:
        """The brake opened at the SYNC of drive time ``now``: plant time 0 there (wall clock reference)."""
        self.t0 = now

    def catch_up(self, now: float) -> float | None:
        """Between SYNCs: after :data:`CATCH_UP_PERIODS` periods without one, the time [s] (at most
        :data:`MAX_STEP`) to move the torque ramp (and on the wall clock the plant) on by; else None."""
        if now - self.last_update <= CATCH_UP_PERIODS * self.wall_period:
            return None
        dt = min(now - self.last_update, MAX_STEP)
        self.last_update = now
        self._last_stamp = None
        return dt

    def rearm(self, now: float) -> None:
        """Operation enabled from ``now``: the SYNC watchdog counts from here."""
        self._seen_at = now
        self._alarm = False

    def wait(self, timeout: float | None, now: float, enabled: bool) -> float | None:
        """``timeout`` [s] (None: no limit) cut to the time left at drive time ``now`` until the watchdog falls due
        (``enabled``, armed): a drive's watchdog is a timer that fires on time, not at the next frame received."""
        if not enabled or self._alarm:
            return timeout
        left = max(self._seen_at + self.timeout_periods * self.wall_period - now, 0.0) + WATCHDOG_SLACK
        return left if timeout is None else min(timeout, left)

    def silent(self, now: float, enabled: bool) -> bool:
        """True once when, ``enabled``, no SYNC came for more than ``timeout_periods`` SYNC periods (the
        watchdog re-arms with the next SYNC or :meth:`rearm`)."""
        if enabled and not self._alarm and now - self._seen_at > self.timeout_periods * self.wall_period:
            self._alarm = True
            return True
        return False
