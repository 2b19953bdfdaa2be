"""One injected time source for lockstep tests: the loop, the timer and the emulated drive all read it."""

from __future__ import annotations


class FakeClock:
    """Time [s] that moves only when told: :meth:`advance`, or by assigning :attr:`now` (alias :attr:`t`)."""

    def __init__(self, start: float = 100.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, dt: float) -> float:
        self.now += dt
        return self.now

    @property
    def t(self) -> float:
        return self.now

    @t.setter
    def t(self, value: float) -> None:
        self.now = value
