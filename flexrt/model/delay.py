"""A true transport delay that is not the designed one: the torque acting over a period, from the commands.

Commands s_k are given one per period, at the period's start. Read ``delay`` periods late (d = n + f, n whole,
0 <= f < 1), the signal acting over period k is s_{k-n-1} for its first f T and s_{k-n} for the rest: a
fractional delay splits the period in two pieces, each held. The offline simulation, the linearised check and
the emulated drive all take their pieces from :func:`pieces` (the drive through :class:`DelayLine`), so a delay
means the same in each.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

EPS = 1e-9  # a fraction of a period below this is none (a delay given as 2.0000000001 is 2 periods)


def split(delay: float) -> tuple[int, float]:
    """(n, f) of a delay of ``delay`` >= 0 periods: n whole periods and the fraction f in [0, 1)."""
    n = math.floor(delay + EPS)
    f = delay - n
    return n, (0.0 if f < EPS else f)


def history_length(delay: float) -> int:
    """How many past commands a delay reads: s_{k-n-1} .. s_{k-1}."""
    return split(delay)[0] + 1


def pieces(delay: float, history: list[Any], value: Any, period: float) -> tuple[list[tuple[float, Any]], list[Any]]:
    """The (duration [s], held value) pieces of one period of ``period`` [s] whose command is ``value``, with
    ``history`` the :func:`history_length` commands before it (oldest first); and the history for the next period.
    Pure: values may be floats, arrays or traced symbols."""
    n, f = split(delay)
    full = [*history, value]  # full[-1] = s_k, full[-1 - n] = s_{k-n}
    if f == 0.0:
        return [(period, full[-1 - n])], full[1:]
    return [(f * period, full[-2 - n]), ((1.0 - f) * period, full[-1 - n])], full[1:]


class DelayLine:
    """:func:`pieces` with its history kept: ``period(value, T)`` gives the pieces of the next period."""

    def __init__(self, delay: float, initial: float = 0.0) -> None:
        self.delay = delay
        self._history: deque[Any] = deque([initial] * history_length(delay), maxlen=history_length(delay))

    def period(self, value: Any, period: float) -> list[tuple[float, Any]]:
        out, history = pieces(self.delay, list(self._history), value, period)
        self._history.append(history[-1])
        return out
