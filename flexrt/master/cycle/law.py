"""What the control loop needs of a control law: :class:`ControlLaw`, one I/O-free object (the same offline and on
the bus; :class:`flexrt.control.runtime.ControlStep` is the one the controllers build), and :data:`StepFactory`, how
``flexrt run`` builds one from the config."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

from flexrt.config import RunConfig


class ControlLaw(Protocol):
    """The control law: ``u = step(k, y)`` [N m] from the link angle y [rad] at t_k = k T."""

    xhat: Sequence[float]  # observer estimate after the last call: q1 [rad], dq1 [rad/s], q2 [rad], dq2 [rad/s]
    dhat: float  # lumped disturbance estimate after the last call [N m]
    # [s] the next sample's real instant minus k T, set by the loop before each call (sensing.timestamps; 0: none)
    sample_offset: float
    uses_motor: bool  # it measures the motor encoder too (0x6064): the loop passes its angle as ``motor``

    # back to the initial state; the loop calls it when control starts, with the first sample's link angle y0 [rad]
    # (the step starts there: its observer at rest at y0, its reference shifted to y0, as make_reference(cfg, y0))
    def reset(self, y0: float | None = None) -> None: ...

    # y None: no sample this period (coast); motor [rad]: the motor angle of the same sample (``uses_motor`` only)
    def __call__(self, k: int, y: float | None, motor: float | None = None) -> float: ...

    def coast(self, k: int) -> None: ...  # period k passed with no SYNC (skipped): nothing sent, the drive held

    def diverged(self) -> bool: ...  # estimate or law output beyond sane bounds, or not finite

    def predicted_link(self) -> float: ...  # the link angle [rad] it predicts for its next sample (NaN: none)

    # the reference it tracks at sample k: x1d(t_k) and its derivatives [rad, rad/s, ...], evaluated once per sample
    # (the loop's following-error watchdog reads it before the step runs on the sample)
    def reference_at(self, k: int) -> Sequence[float]: ...


StepFactory = Callable[[RunConfig, str], ControlLaw]  # (config, controller name) -> a fresh step
