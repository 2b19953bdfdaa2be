"""Build model objects from a :class:`~flexrt.config.RunConfig` (shared by sim, check, design and emulator).

Every builder depends on the (frozen, validated) config alone, so the offline simulation, the control step and
the emulated drive, built from one config, see the same plant, reference, disturbance and drive units.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from flexrt.config import RunConfig
from flexrt.errors import ConfigError
from flexrt.model.noise import EncoderNoise
from flexrt.model.plant import Mode, Plant, PlantParams, joint_frequency
from flexrt.model.scaling import Scaling
from flexrt.model.trajectories import (
    RampedReference,
    SineDisturbance,
    SineReference,
    SmoothStepReference,
    StepDisturbance,
    ZeroDisturbance,
)
from flexrt.ops import SCALAR, Ops

Reference = Callable[[float], tuple[float, float, float, float, float]]
"""t [s] -> (r, dr, d2r, d3r, d4r): the reference [rad] and its first four time derivatives."""


def nominal_params(cfg: RunConfig) -> PlantParams:
    """The model the observer and the laws know (``plant`` of the config, unperturbed)."""
    p = cfg.plant
    return PlantParams(I=p.I, J=p.J, K=p.K, M=p.M, L=p.L, g=p.g, a1=p.a1, a2=p.a2, c1=p.c1, c2=p.c2, c3=p.c3)


def true_params(cfg: RunConfig) -> PlantParams:
    """The simulated or emulated arm: the nominal model with ``plant.perturbation`` applied (friction unchanged)."""
    d = cfg.plant.perturbation
    return nominal_params(cfg).perturbed(d.get("I", 0.0), d.get("J", 0.0), d.get("K", 0.0), d.get("MgL", 0.0))


def make_reference(cfg: RunConfig, y0: float | None = None) -> Reference:
    """The link-angle reference x1d(t) with its first four derivatives (the laws need up to the 4th).

    ``y0`` [rad]: the link angle measured when control starts (sample k = 0). The reference then starts there:
    x1d(t) + (y0 - x1d(0)) (1 - b(t / T_r)), the shift ramped out over T_r = ``reference.ramp_in`` [s] by a C4-smooth
    step (:class:`~flexrt.model.trajectories.RampedReference`). The very x1d object when y0 is None, when y0 = x1d(0) (a
    no-op, bit for bit) or with ``ramp_in`` null (the reference as configured, a jump if the arm is elsewhere).
    """
    r = cfg.reference
    base: Reference = (SineReference(r.amplitude, r.omega, r.offset) if r.kind == "sine"
                       else SmoothStepReference(r.start, r.end, r.t0, r.rise_time))
    if y0 is None or r.ramp_in is None:
        return base
    offset = y0 - base(0.0)[0]
    return base if offset == 0.0 else RampedReference(base, offset, r.ramp_in)


def make_disturbance(cfg: RunConfig) -> Callable[[float], float]:
    """tau_d(t) [N m], the disturbance torque on the motor (unknown to the controllers)."""
    d = cfg.disturbance
    if d.kind == "zero":
        return ZeroDisturbance()
    if d.kind == "sine":
        return SineDisturbance(d.amplitude, d.omega)
    return StepDisturbance(d.amplitude, d.time)


def max_disturbance(cfg: RunConfig) -> float:
    """max |tau_d| [N m] of the configured disturbance profile."""
    return 0.0 if cfg.disturbance.kind == "zero" else abs(cfg.disturbance.amplitude)


def make_plant(cfg: RunConfig, params: PlantParams | None = None, ops: Ops = SCALAR, **arrays: Any) -> Plant:
    """The true plant (perturbed, with the torque gain and modes of ``plant``) integrated at ``plant.substeps`` RK4
    steps per control period. ``arrays``: I, J, K, mgl overriding the parameters' (one entry per plant)."""
    return Plant(params or true_params(cfg), cfg.period / cfg.plant.substeps, make_disturbance(cfg), ops,
                 torque_gain=cfg.plant.torque_gain, drive_train=mode(cfg, "drive_train"),
                 link_mode=mode(cfg, "link_mode"), **arrays)


def mode(cfg: RunConfig, which: str) -> Mode | None:
    """The true plant's ``plant.drive_train`` or ``plant.link_mode`` in SI (None: absent): its frequency from the
    nominal joint's, its spring and damper from the nominal inertia it splits (J for the drive train, I for the
    link)."""
    m = getattr(cfg.plant, which)
    if m is None:
        return None
    nominal = nominal_params(cfg)
    omega = 2.0 * math.pi * m.frequency_hz if m.frequency_hz is not None else m.frequency_ratio * joint_frequency(
        nominal)
    return Mode.of(omega, m.damping, m.inertia_fraction, nominal.J if which == "drive_train" else nominal.I)


def true_delay(cfg: RunConfig) -> float | None:
    """The true transport delay [periods] where it is not the designed one (``plant.delay_periods``), else None."""
    d = cfg.plant.delay_periods
    return None if d is None or d == cfg.sensing.delay_periods else float(d)


def emulated_extra_delay(cfg: RunConfig) -> float | None:
    """The delay [periods] an emulated drive adds to its own (it applies a torque at the SYNC after the command,
    one period after its sample) to play ``plant.delay_periods``; None: none. Raises ConfigError for a true delay
    shorter than the drive's period, which no drive can play."""
    d = cfg.plant.delay_periods
    if d is None:
        return None
    if d < 1.0:
        raise ConfigError(f"plant.delay_periods: the emulated drive applies a torque one period after its sample at "
                          f"the earliest; {d:g} periods can only be simulated (flexrt sim)")
    return d - 1.0 if d > 1.0 else None


def encoder_noise(cfg: RunConfig) -> EncoderNoise | None:
    """The encoders' noise of ``plant.encoder_noise`` (None: none)."""
    p = cfg.plant
    return EncoderNoise(p.encoder_noise, p.noise_seed, cfg.period) if p.encoder_noise > 0.0 else None


def drive_scaling(cfg: RunConfig) -> Scaling:
    """The drive's encoder resolutions and torque units (``drive`` of the config)."""
    d = cfg.drive
    return Scaling(d.link_counts_per_rev, d.motor_counts_per_rev, d.rated_torque_mNm, d.max_torque_permille)
