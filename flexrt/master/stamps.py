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

t_0 is the stamp of sample 0 (control start: plant time 0 of a drive that released its brake at that SYNC), so
delta_0 = 0. Pure: no I/O, no allocation.
"""

from __future__ import annotations

import math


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

    def stamp(self, sent: float, echo: float) -> float:
        """The stamp [s, loop clock] of a SYNC sent at ``sent`` whose echo was stamped ``echo`` (NaN: none)."""
        if self.mode == "sync_echo":
            if echo == echo:
                return echo
            self.fallbacks += 1
        return sent

    def offset(self, k: int, sent: float, echo: float) -> float:
        """delta_k [s] of sample ``k`` (its SYNC's send / echo stamps as in :meth:`stamp`); 0 without stamps."""
        if not self.on:
            return 0.0
        t = self.stamp(sent, echo)
        if k == 0:
            self.t0 = t
        return (t - self.t0) / self.time_scale - k * self.period
