"""The simulated world's sections: the arm (nominal model and true plant), what it is asked to track, the disturbance
it meets, and how the offline simulation samples it (``plant:``, ``reference:``, ``disturbance:``, ``sensing:``).

SI units throughout. The true plant's departures from the model (its modes and bounds) are in
:mod:`flexrt.config.trueplant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from flexrt.config.jitter import JitterConfig
from flexrt.config.trueplant import ModeConfig


@dataclass(frozen=True)
class PlantConfig:
    """Nominal model (what observer and controllers know) and the true plant's deviation from it."""

    I: float = 1.35e-4
    J: float = 2.16e-3
    K: float = 7.47
    M: float = 0.2
    L: float = 0.02
    g: float = 9.8
    a1: float = 0.0163
    a2: float = 0.00811
    c1: float = 15.0
    c2: float = 15.0
    c3: float = 1.5
    # true plant = nominal * (1 + perturbation) for I, J, K, MgL
    perturbation: dict[str, float] = field(default_factory=lambda: {"I": 0.15, "J": -0.15, "K": -0.15, "MgL": 0.15})
    substeps: int = 10  # RK4 steps per control period
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    # what the true arm and drive do beyond the model (flexrt.config.trueplant; the controllers never see it)
    torque_gain: float = 1.0  # the plant receives torque_gain x the commanded torque (kt error)
    delay_periods: float | None = None  # true transport delay [periods, fractional]; null: sensing.delay_periods
    drive_train: ModeConfig | None = None  # a motor-side mode between the rotor and the joint's spring
    link_mode: ModeConfig | None = None  # a second link-side mode beyond the link encoder
    encoder_noise: float = 0.0  # [counts] std of normal noise on each encoder reading, before quantisation
    noise_seed: int = 0


@dataclass(frozen=True)
class ReferenceConfig:
    kind: Literal["sine", "smooth_step"] = "sine"
    amplitude: float = 2.0 * math.pi  # sine [rad]
    omega: float = 1.0  # sine [rad/s]
    offset: float = 0.0  # sine [rad]
    start: float = 0.0  # smooth_step [rad]
    end: float = 1.0  # smooth_step [rad]
    t0: float = 0.5  # smooth_step start time [s]
    rise_time: float = 1.0  # smooth_step duration [s]
    # [s] control starts from the measured link angle y0: x1d(t) + (y0 - x1d(0)) (1 - b(t / ramp_in)), b a C4 smooth
    # step (no-op when y0 = x1d(0)); null: the reference as given (a jump to x1d(0) if the arm is elsewhere)
    ramp_in: float | None = 2.0


@dataclass(frozen=True)
class DisturbanceConfig:
    kind: Literal["zero", "sine", "step"] = "sine"
    amplitude: float = 0.1  # [N m]
    omega: float = 1.0  # sine [rad/s]
    time: float = 1.0  # step time [s]


@dataclass(frozen=True)
class SensingConfig:
    """Digital timing and quantisation of the offline simulation (defaults: what the drive does)."""

    delay_periods: int = 1  # torque computed from sample k acts from t_{k+1} (1) or t_k (0)
    quantise_link: bool = True
    quantise_torque: bool = True
    # the sample's real instant, used by the observer (docs/design.md "Time-stamped samples"): none (k T assumed),
    # sync_send (the master's clock as the SYNC leaves), sync_echo (the bus stamp of the SYNC's own echo), drive (the
    # drive's own 0x1013 stamp of its latch, in TPDO2 of drive.pdo_layout compact_stamped); offline,
    # any of the stamps gives the step the true offset plus a normal stamp error of std stamp_error_us
    timestamps: Literal["none", "sync_send", "sync_echo", "drive"] = "none"
    stamp_error_us: float = 0.0
    # offline only: the sampling instants' offsets from the k T grid that the simulation plays (the bench's jitter)
    latch_jitter: JitterConfig = field(default_factory=JitterConfig)
