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
    """Nominal model (what observer and controllers know) and the true plant's deviation from it.

    The arm of eq. 1: link angle q1 behind a joint spring K from the motor angle q2, gravity on the link, the
    friction f(v) = -a1 tanh(c1 v) - a2 [tanh(c2 v) - tanh(c3 v)] of eq. 2 on the motor rate
    (:mod:`flexrt.model.plant`).
    """

    I: float = 1.35e-4  #: [kg m^2] link inertia
    J: float = 2.16e-3  #: [kg m^2] motor inertia
    K: float = 7.47  #: [N m/rad] joint stiffness
    M: float = 0.2  #: [kg] link mass
    L: float = 0.02  #: [m] link length to its centre of mass
    g: float = 9.8  #: [m/s^2] gravity
    a1: float = 0.0163  #: [N m] friction level (eq. 2)
    a2: float = 0.00811  #: [N m] Stribeck level (eq. 2)
    c1: float = 15.0  #: [s/rad] friction shape of the a1 term (eq. 2)
    c2: float = 15.0  #: [s/rad] friction shape of the Stribeck hump's rise (eq. 2; missing in the paper)
    c3: float = 1.5  #: [s/rad] friction shape of the Stribeck hump's fall (eq. 2)
    #: the true plant's parameters: nominal x (1 + perturbation) for I, J, K and MgL (keys I, J, K, MgL)
    perturbation: dict[str, float] = field(default_factory=lambda: {"I": 0.15, "J": -0.15, "K": -0.15, "MgL": 0.15})
    substeps: int = 10  #: RK4 steps per control period of the plant's integration
    #: [rad, rad/s, rad, rad/s] the plant's state at t = 0: q1, dq1, q2, dq2
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    #: the plant receives torque_gain x the commanded torque (a drive's or motor's kt error; the controllers never
    #: see it, :mod:`flexrt.config.trueplant`)
    torque_gain: float = 1.0
    #: [periods] the true transport delay from a sample to its torque, fractional periods included (null: the
    #: designed ``sensing.delay_periods``)
    delay_periods: float | None = None
    #: a motor-side mode between the rotor and the joint's spring, in the true plant only (null: none)
    drive_train: ModeConfig | None = None
    #: a second link-side mode beyond the link encoder, in the true plant only (null: none)
    link_mode: ModeConfig | None = None
    encoder_noise: float = 0.0  #: [counts] std of normal noise on each encoder reading, before quantisation
    noise_seed: int = 0  #: seed of the encoder noise


@dataclass(frozen=True)
class ReferenceConfig:
    """The link angle x1d(t) the controllers track."""

    kind: Literal["sine", "smooth_step"] = "sine"  #: the reference's shape
    amplitude: float = 2.0 * math.pi  #: [rad] sine: amplitude
    omega: float = 1.0  #: [rad/s] sine: angular frequency
    offset: float = 0.0  #: [rad] sine: offset
    start: float = 0.0  #: [rad] smooth_step: the angle before the step
    end: float = 1.0  #: [rad] smooth_step: the angle after the step
    t0: float = 0.5  #: [s] smooth_step: start time
    rise_time: float = 1.0  #: [s] smooth_step: duration of the step
    #: [s] control starts from the measured link angle y0: x1d(t) + (y0 - x1d(0)) (1 - b(t / ramp_in)), b a C4
    #: smooth step (no-op when y0 = x1d(0)); null: the reference as given (a jump to x1d(0) if the arm is elsewhere)
    ramp_in: float | None = 2.0


@dataclass(frozen=True)
class DisturbanceConfig:
    """The torque disturbance tau_d(t) on the motor side of the offline plant and the emulated drive's plant."""

    kind: Literal["zero", "sine", "step"] = "sine"  #: the disturbance's shape
    amplitude: float = 0.1  #: [N m] sine: amplitude; step: its height
    omega: float = 1.0  #: [rad/s] sine: angular frequency
    time: float = 1.0  #: [s] step: the time it comes on


@dataclass(frozen=True)
class SensingConfig:
    """Digital timing and quantisation of the offline simulation (defaults: what the drive does)."""

    #: [periods] the torque computed from sample k acts from t_{k+1} (1) or from t_k (0)
    delay_periods: int = 1
    quantise_link: bool = True  #: the link angle quantised to the link encoder's counts per revolution
    quantise_torque: bool = True  #: the torque quantised to the drive's per-mille of the rated torque
    #: the sample's real instant, used by the observer (docs/design.md "Time-stamped samples"): none (k T assumed),
    #: sync_send (the master's clock as the SYNC leaves), sync_echo (the bus stamp of the SYNC's own echo), drive (the
    #: drive's own 0x1013 stamp of its latch, in TPDO2 of drive.pdo_layout compact_stamped); offline, any of the
    #: stamps gives the step the true offset plus a normal stamp error of std ``stamp_error_us``
    timestamps: Literal["none", "sync_send", "sync_echo", "drive"] = "none"
    stamp_error_us: float = 0.0  #: [us] offline: std of the normal error of each sample's time stamp
    #: offline only: the sampling instants' offsets from the k T grid that the simulation plays (the bench's jitter)
    latch_jitter: JitterConfig = field(default_factory=JitterConfig)
