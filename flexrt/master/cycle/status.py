"""The live status line of a running loop: control time, RMS e1 so far, missed samples, late frames.

:class:`StatusLine` is called after every cycle's RPDO1 (outside the sample-to-command path) and prints at most one
line per ``period`` [s of the loop clock], never one per cycle. Its running sums are fed by the cycle
(:meth:`StatusLine.add`: two float operations); the formatting and the write happen only when a line is due.
"""

from __future__ import annotations

import math
from collections.abc import Callable


class StatusLine:
    """``say(line)`` every ``period`` [s] (0: never) with what :meth:`add` and :meth:`due` are given."""

    def __init__(self, period: float, say: Callable[[str], None] | None) -> None:
        self.period = period if say is not None else 0.0
        self.say = say
        self._next = -math.inf
        self.e1_sq = 0.0  # sum of e1^2 over the control samples so far [rad^2]
        self.e1_n = 0

    def add(self, e1: float) -> None:
        """A control sample's tracking error e1 = y - x1d [rad]."""
        self.e1_sq += e1 * e1
        self.e1_n += 1

    @property
    def rms_e1(self) -> float:
        """RMS e1 over the control samples so far [rad] (NaN before the first)."""
        return math.sqrt(self.e1_sq / self.e1_n) if self.e1_n else math.nan

    def due(self, now: float, t: float, missed: int, late: int) -> None:
        """At loop time ``now`` [s]: the line, if one is due (control time ``t`` [s], counters so far)."""
        if not self.period or now < self._next:
            return
        following = self._next + self.period
        self._next = following if following > now else now + self.period  # on the grid, no burst after a stall
        if self.say is not None and self.e1_n:
            try:
                self.say(f"status: t {t:6.2f} s, RMS e1 {self.rms_e1 * 1e3:7.3f} mrad, missed {missed}, late {late}")
            except (OSError, ValueError):  # nobody reads it any more (the parent died: broken pipe): the run goes on
                self.period = 0.0
