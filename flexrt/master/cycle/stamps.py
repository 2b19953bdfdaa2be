"""The real sampling instant of each control sample, from a stamp of its SYNC (``sensing.timestamps``).

A drive latches its encoders when the SYNC reaches it; the master sends each SYNC at its timer's deadline plus its
wake-up lateness, so sample k is taken at t_k = t_0 + k T + delta_k, not at k T. The control step is told delta_k
(:attr:`~flexrt.control.runtime.ControlStep.sample_offset`) and refers the sample back to its grid
(docs/design.md "Time-stamped samples"). The stamp of a SYNC, on the loop's clock:

``sync_send``
    the loop's clock right after ``bus.send(SYNC)`` returned (the frame is on its way: the bus's own path after
    the send is not seen);
``sync_echo``
    the bus's receive stamp of the SYNC's own echo (``receive_own_messages``): socketcan's kernel stamp, the
    loopback hub's stamp of the frame (the instant the emulated drive latches on); ``sync_send`` for a cycle
    without the echo (counted in :attr:`SampleStamps.fallbacks`).

``drive``
    the drive's own stamp of its latch: CiA 301's high-resolution time stamp 0x1013 [us, UNSIGNED32], which a drive
    that has it writes when it latches on SYNC and sends in TPDO2 of ``drive.pdo_layout: compact_stamped``. It
    counts on the drive's clock, whose rate differs from the master's by tens of ppm (1 ms over 20 s at 50 ppm):
    the stamps are unwrapped and their rate against the master's is fitted by least squares on the SYNC's echo
    stamps (its send stamps without echo): the slope of drive time against the loop's clock since sample 0, O(1)
    per sample, taken as 1 for the first :data:`MIN_FIT` samples. The echo is the better abscissa: the send stamp
    misses the bus's path, whose stalls (up to ms on a loaded host) would tilt the fit.

t_0 is the stamp of sample 0 (control start: plant time 0 of a drive that released its brake at that SYNC), so
delta_0 = 0. No I/O, no allocation.
"""

from __future__ import annotations

import math
from typing import Any

from flexrt.master import pdomap

MIN_FIT = 500  # samples before the drive clock's fitted rate is used (its error: ~jitter x sqrt(12 / n))
WRAP = 1 << 32  # 0x1013 wraps here [us]
MAX_PERIODS = 1.0  # an offset beyond +-this many periods is no sampling instant (a bogus stamp): 0 is used instead

def stamp_mode(cfg: Any) -> str:
    """The stamps a run's controller uses: ``sensing.timestamps``, but none against the emulator on its sync clock
    (``emulator.clock: sync``), whose plant moves by whole periods of the master's grid: it latches on the k T grid
    however late the SYNC, so a stamp's offset would correct an error the samples do not have."""
    return "none" if cfg.emulator.clock == "sync" else str(cfg.sensing.timestamps)


class SampleStamps:
    """The offsets delta_k [s] of ``mode``'s stamps (``none``: always 0) for control period ``period`` [s] on a
    wall clock slowed by ``time_scale``."""

    def __init__(self, mode: str, period: float, time_scale: float = 1.0) -> None:
        self.mode = mode
        self.on = mode != "none"
        self.period = period
        self.time_scale = time_scale
        self.t0 = math.nan  # [s, loop clock] the stamp of sample 0
        self.fallbacks = 0  # samples without their echo, stamped at the send (sync_echo)
        self.rejected = 0  # offsets beyond MAX_PERIODS periods, not used (the sample taken as on the grid)
        self.max_offset = MAX_PERIODS * period  # [s]
        self._raw = 0  # drive: the last 0x1013 value [us] and the drive time since sample 0 [us]
        self._elapsed = 0
        self._sums = [0.0] * 5  # drive: n, sum m, sum x, sum m^2, sum m x (m: loop time, x: drive time since sample 0)
        self.rate = 1.0  # drive: loop-clock seconds per drive-clock second (fitted)

    def stamp(self, sent: float, echo: float) -> float:
        """The stamp [s, loop clock] of a SYNC sent at ``sent`` whose echo was stamped ``echo`` (NaN: none)."""
        if self.mode == "sync_echo":
            if echo == echo:
                return echo
            self.fallbacks += 1
        return sent

    def of_cycle(self, k: int, outbox: Any, inbox: Any) -> float:
        """delta_k [s] of the cycle's sample ``k``: its SYNC's stamps as the loop's
        :class:`~flexrt.master.cycle.outbox.Outbox` and :class:`~flexrt.master.cycle.inbox.Inbox` took them
        (:meth:`offset`)."""
        return self.offset(k, outbox.sync_after, inbox.sync_echo_at, inbox.sample.values[pdomap.STAMP])

    def offset(self, k: int, sent: float, echo: float, drive: int = 0) -> float:
        """delta_k [s] of sample ``k`` (its SYNC's send / echo stamps as in :meth:`stamp`, ``drive`` the drive's
        0x1013 value [us] of it); 0 without stamps."""
        if not self.on:
            return 0.0
        if self.mode == "drive":
            delta = self._drive(k, echo if echo == echo else sent, drive)
        else:
            t = self.stamp(sent, echo)
            if k == 0:
                self.t0 = t
            delta = (t - self.t0) / self.time_scale - k * self.period
        if -self.max_offset <= delta <= self.max_offset:
            return delta
        self.rejected += 1  # a SYNC a period late would have been a skipped period: the stamp is wrong
        return 0.0

    def _drive(self, k: int, sent: float, raw: int) -> float:
        """delta_k from the drive's stamp ``raw`` [us] (the SYNC stamped ``sent`` on the loop clock, for the rate
        fit): its time since sample 0, at the fitted rate, minus k T."""
        sums = self._sums
        if k == 0:
            self.t0, self._elapsed = sent, 0
            sums[:] = (0.0, 0.0, 0.0, 0.0, 0.0)
            self.rate = 1.0
        else:
            self._elapsed += (raw - self._raw) % WRAP
        self._raw = raw
        x = self._elapsed * 1e-6 / self.time_scale  # [s] drive time since sample 0
        m = (sent - self.t0) / self.time_scale  # [s] loop time since sample 0
        sums[0] += 1.0
        sums[1] += m
        sums[2] += x
        sums[3] += m * m
        sums[4] += m * x
        n = sums[0]
        if n >= MIN_FIT:
            smm = sums[3] - sums[1] * sums[1] / n
            smx = sums[4] - sums[1] * sums[2] / n
            if smm > 0.0 and smx > 0.0:
                self.rate = smm / smx  # 1 / (the slope of x against m)
        return self.rate * x - k * self.period
