"""The control sections: each entry of ``controllers:`` (the law, its command filter) and its observer (pole placement
or raw gains, the encoders it corrects on)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal


@dataclass(frozen=True)
class ObserverDesignConfig:
    """Pole placement of the matched-channel ILO (eq. 7) for the configured sample period."""

    channel: int = 4  # learning channel (state index 1..4 carrying the lumped disturbance)
    pattern: Literal["coincident", "butterworth", "explicit"] = "butterworth"
    radius: float = 400.0  # [rad/s] (coincident: all poles at s = -radius)
    poles: tuple[complex, ...] = ()  # explicit continuous-time poles [rad/s], 5 of them (6 with two encoders)


@dataclass(frozen=True)
class ObserverGainsConfig:
    """Raw ILO gains as in eq. 7: L (4), mu1 (4 diagonal or 4x4), mu2 (4)."""

    L: tuple[float, ...] = ()
    mu1: tuple[Any, ...] = ()
    mu2: tuple[float, ...] = ()


@dataclass(frozen=True)
class ObserverConfig:
    friction_in_model: bool = True
    delay_aware: bool = True  # fed the torque actually acting (u_{k-1} with a one-period delay)
    design: ObserverDesignConfig | None = None
    gains: ObserverGainsConfig | None = None
    # the angles the observer corrects on: [link] (the paper's y = q1) or [link, motor] (both encoders, 0x6064 too:
    # 6 design poles, learning on the link side and the matched channel; docs/design.md "Two encoders")
    measure: tuple[Literal["link", "motor"], ...] = ("link",)


@dataclass(frozen=True)
class FilterConfig:
    wn: float = 800.0  # command filter natural frequency [rad/s]
    zeta: float = 0.9
    initialise: bool = True  # b_i,1c(0) = b_i(0), sequentially


@dataclass(frozen=True)
class ControllerConfig:
    kind: Literal["cfb_paper", "cfb_delta", "smc_backstepping"]
    k: tuple[float, ...] = (53.1, 42.4, 51.7, 67.7)
    kappa: float = 0.01  # cfb_delta: replaces a23 in eq. 26
    filter: FilterConfig = field(default_factory=FilterConfig)
    predictor: bool = False  # cfb_delta: control law on the observer's prediction for t_{k+1}
    torque_lowpass: float | None = None  # first-order low-pass on the torque [rad/s]; None = off
    eta: float | None = None  # smc: switching gain [N m]; None = 1.2 max|tau_d| + 0.05
    boundary_layer: float | None = None  # smc: saturation width on s; None = sign
    true_states: bool = False  # offline diagnostic: the law gets the true states and disturbances
    require_margins: bool = False  # flexrt check fails this controller if it misses a margin of `margins:`
    observer: ObserverConfig = field(default_factory=ObserverConfig)
