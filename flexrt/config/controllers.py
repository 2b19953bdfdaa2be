"""The control sections: each entry of ``controllers:`` (the law, its command filter) and its observer (pole placement
or raw gains, the encoders it corrects on)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal


@dataclass(frozen=True)
class ObserverDesignConfig:
    """Pole placement of the matched-channel ILO (eq. 7) for the configured sample period."""

    #: the learning channel: the state index (2 or 4) that carries the lumped disturbance
    channel: int = 4
    #: where the continuous-time poles lie: all at s = -radius (coincident), on a Butterworth circle of that radius,
    #: or as given in ``poles`` (explicit); placed at z = exp(s T) for the configured period
    pattern: Literal["coincident", "butterworth", "explicit"] = "butterworth"
    radius: float = 400.0  #: [rad/s] the poles' radius (coincident, butterworth)
    #: [rad/s] explicit: the continuous-time poles, 5 of them (6 with two encoders), each with negative real part
    poles: tuple[complex, ...] = ()


@dataclass(frozen=True)
class ObserverGainsConfig:
    """Raw ILO gains as in eq. 7: L (4), mu1 (4 diagonal or 4x4), mu2 (4); 8, 4 and 8 values with two encoders."""

    L: tuple[float, ...] = ()  #: the observer's correction gains on the output error (eq. 7)
    mu1: tuple[Any, ...] = ()  #: the learning law's gain: 4 values (its diagonal) or 4 rows of 4 (eq. 7)
    mu2: tuple[float, ...] = ()  #: the learning law's gains on the output error (eq. 7)


@dataclass(frozen=True)
class ObserverConfig:
    """The iterative learning observer (ILO) that estimates the states and the lumped disturbance for the law."""

    #: the friction model (eq. 2) in the observer's motor dynamics (false: friction left to the lumped disturbance,
    #: as the paper has it)
    friction_in_model: bool = True
    delay_aware: bool = True  #: fed the torque actually acting (u_{k-1} with a one-period delay)
    design: ObserverDesignConfig | None = None  #: its gains by pole placement (exactly one of design and gains)
    gains: ObserverGainsConfig | None = None  #: its gains as given (exactly one of design and gains)
    #: the angles the observer corrects on: [link] (the paper's y = q1) or [link, motor] (both encoders, 0x6064 too:
    #: 6 design poles, learning on the link side and the matched channel; docs/design.md "Two encoders")
    measure: tuple[Literal["link", "motor"], ...] = ("link",)


@dataclass(frozen=True)
class FilterConfig:
    """The second-order command filter of the backstepping steps (eq. 21, in its consistent form)."""

    wn: float = 800.0  #: [rad/s] natural frequency
    zeta: float = 0.9  #: damping ratio
    initialise: bool = True  #: each filter starts at its input's first value: b_i,1c(0) = b_i(0), sequentially


@dataclass(frozen=True)
class ControllerConfig:
    """One controller: the control law, its gains and command filter, and its observer."""

    #: the law: cfb_paper (the paper's command-filtered backstepping, eq. 26 as printed), cfb_delta (with kappa in
    #: place of a23, on the spring deflection; docs/design.md "Deviations from the paper") or smc_backstepping
    kind: Literal["cfb_paper", "cfb_delta", "smc_backstepping"]
    k: tuple[float, ...] = (53.1, 42.4, 51.7, 67.7)  #: the backstepping gains k1..k4
    kappa: float = 0.01  #: [1/s^2] cfb_delta: replaces a23 in eq. 26
    filter: FilterConfig = field(default_factory=FilterConfig)  #: the command filter
    predictor: bool = False  #: cfb_delta: control law on the observer's prediction for t_{k+1}
    torque_lowpass: float | None = None  #: [rad/s] first-order low-pass on the torque; null: off
    eta: float | None = None  #: [N m] smc: switching gain; null: 1.2 max abs(tau_d) + 0.05
    boundary_layer: float | None = None  #: smc: saturation width on the sliding variable s; null: sign(s)
    true_states: bool = False  #: offline diagnostic: the law gets the true states and disturbances
    require_margins: bool = False  #: ``flexrt check`` fails this controller if it misses a margin of ``margins:``
    observer: ObserverConfig = field(default_factory=ObserverConfig)  #: the controller's observer
