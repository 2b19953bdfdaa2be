"""Reference trajectories (with derivatives up to the 4th) and disturbance torques, all functions of t [s].

Pure and immutable: a reference returns (r, dr, d2r, d3r, d4r) [rad, rad/s, ..., rad/s^4] at t, a disturbance
a torque [N m]; both are defined for every float t (a step holds its initial value before it starts).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class SineReference:
    """r(t) = offset + amplitude sin(omega t) [rad], omega in rad/s."""

    amplitude: float
    omega: float
    offset: float = 0.0

    def __call__(self, t: float) -> tuple[float, float, float, float, float]:
        a, w = self.amplitude, self.omega
        s, c = math.sin(w * t), math.cos(w * t)
        w2 = w * w
        return (self.offset + a * s, a * w * c, -a * w2 * s, -a * w2 * w * c, a * w2 * w2 * s)


@dataclass(frozen=True)
class SmoothStepReference:
    """From ``start`` to ``end`` [rad] over ``duration`` s beginning at ``t0``, C4-smooth (9th-order polynomial)."""

    start: float
    end: float
    t0: float
    duration: float

    # s(u) = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9: zero 1st..4th derivatives at u = 0 and 1
    _C = (126.0, -420.0, 540.0, -315.0, 70.0)

    def __call__(self, t: float) -> tuple[float, float, float, float, float]:
        h = self.end - self.start
        u = (t - self.t0) / self.duration
        if u <= 0.0:
            return (self.start, 0.0, 0.0, 0.0, 0.0)
        if u >= 1.0:
            return (self.end, 0.0, 0.0, 0.0, 0.0)
        out = [0.0] * 5
        for order in range(5):
            acc = 0.0
            for i, c in enumerate(self._C):
                n = 5 + i
                if n - order < 0:
                    continue
                coeff = c * math.perm(n, order)
                acc += coeff * u ** (n - order)
            out[order] = acc * h / self.duration**order
        out[0] += self.start
        return (out[0], out[1], out[2], out[3], out[4])


def _step_tables() -> tuple[tuple[float, ...], ...]:
    """Per derivative order 0..4: the coefficients of d^n/du^n of SmoothStepReference's s(u), highest power first
    (for Horner's rule), down to u^0."""
    out = []
    for order in range(5):
        coeffs = [0.0] * (10 - order)  # index = power
        for i, c in enumerate(SmoothStepReference._C):
            coeffs[5 + i - order] = c * math.perm(5 + i, order)
        out.append(tuple(reversed(coeffs)))
    return tuple(out)


def _horner(coeffs: tuple[float, ...], u: float) -> float:
    acc = 0.0
    for c in coeffs:
        acc = acc * u + c
    return acc


_STEP_TABLES = _step_tables()


@dataclass(frozen=True)
class RampedReference:
    """``base`` shifted to start at the measured link angle: x1d(t) + offset (1 - b(t / duration)) [rad].

    ``offset`` = y0 - x1d(0) [rad]; b is the C4-smooth step of :class:`SmoothStepReference` (b(0) = 0, b(1) = 1,
    its 1st..4th derivatives zero at both ends), so the shift and its first four derivatives (the laws use them)
    are continuous and vanish at t = ``duration`` [s]; from then on the reference is ``base`` itself (its value,
    bit for bit). Before t = 0 the shift is the whole ``offset``.
    """

    base: Callable[[float], tuple[float, float, float, float, float]]
    offset: float
    duration: float
    _scale: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # d^n/dt^n of -offset b(t/T) = -offset/T^n b^(n)(u)
        object.__setattr__(self, "_scale", tuple(-self.offset / self.duration**n for n in range(5)))

    def __call__(self, t: float) -> tuple[float, float, float, float, float]:
        u = t / self.duration
        if u >= 1.0:
            return self.base(t)
        r = self.base(t)
        if u <= 0.0:
            return (r[0] + self.offset, r[1], r[2], r[3], r[4])
        scale = self._scale
        out = [r[n] + scale[n] * _horner(_STEP_TABLES[n], u) for n in range(5)]
        out[0] += self.offset
        return (out[0], out[1], out[2], out[3], out[4])


@dataclass(frozen=True)
class ZeroDisturbance:
    """tau_d(t) = 0."""

    def __call__(self, t: float) -> float:
        return 0.0


@dataclass(frozen=True)
class SineDisturbance:
    """tau_d(t) = amplitude sin(omega t) [N m]."""

    amplitude: float
    omega: float

    def __call__(self, t: float) -> float:
        return self.amplitude * math.sin(self.omega * t)


@dataclass(frozen=True)
class StepDisturbance:
    """tau_d(t) = amplitude [N m] for t >= time [s], else 0."""

    amplitude: float
    time: float

    def __call__(self, t: float) -> float:
        return self.amplitude if t >= self.time else 0.0
