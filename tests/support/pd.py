"""A stand-in control law for the cycle's tests: PD on the link angle, with the ``ControlStep`` interface."""

from __future__ import annotations

import math

from flexrt.config import RunConfig
from flexrt.model.build import make_reference

PD_GAINS = (40.0, 2.0)  # [N m/rad], [N m s/rad]


class PdStep:
    """PD towards ``target`` [rad]; a missed sample (y None) holds the last angle. ``calls`` lists the k's."""

    uses_motor = False
    sample_offset = 0.0

    def __init__(self, cfg: RunConfig, name: str = "pd", target: float = 0.5) -> None:
        self.T = cfg.period
        self.cfg = cfg
        self.target = target
        self.reset()

    def reset(self, y0: float | None = None) -> None:
        self.reference = make_reference(self.cfg, y0)  # what the loop's following-error watchdog measures against
        self.y_prev: float | None = None
        self.xhat = (0.0, 0.0, 0.0, 0.0)
        self.dhat = 0.0
        self.calls: list[int] = []

    def coast(self, k: int) -> None:
        pass

    def diverged(self) -> bool:
        return not all(math.isfinite(v) for v in self.xhat)

    def reference_at(self, k: int) -> tuple[float, ...]:
        return self.reference(k * self.T)

    def predicted_link(self) -> float:
        return math.nan  # no observer: its samples are not gated

    def __call__(self, k: int, y: float | None, motor: float | None = None) -> float:
        if y is None:
            y = 0.0 if self.y_prev is None else self.y_prev
        v = 0.0 if self.y_prev is None else (y - self.y_prev) / self.T
        self.y_prev = y
        self.calls.append(k)
        self.xhat = (y, v, y, v)
        u = PD_GAINS[0] * (self.target - y) - PD_GAINS[1] * v
        return round(max(-1.0, min(1.0, u)) * 1000.0) / 1000.0
