"""Linearised stability check: spectral radii of the observer error system and of the sampled closed loop.

The closed loop (true plant over one period + observer + law + delay + torque low-pass) is the very same code
as the simulation, linearised numerically (central differences) about the origin with zero reference and
disturbance, ideal sensing and the friction removed from plant and model (its slope at zero speed is a strong
damping that vanishes at speed; without it the check is the conservative one). The sliding-mode switching term
is left out (it has no linearisation). Radius < 1 means locally stable.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from flexrt.config import DisturbanceConfig, ReferenceConfig, RunConfig, SensingConfig
from flexrt.control.observer import spectral_radius
from flexrt.control.runtime import ControlStep, observer_gains
from flexrt.model.build import nominal_params
from flexrt.model.plant import Plant, PlantParams
from flexrt.sim.trial import corner_factors

CORNER_SPREAD = 0.15


def _linearisation_config(cfg: RunConfig) -> RunConfig:
    plant = replace(cfg.plant, a1=0.0, a2=0.0, initial_state=(0.0, 0.0, 0.0, 0.0))
    return replace(cfg, plant=plant, reference=ReferenceConfig(kind="sine", amplitude=0.0),
                   disturbance=DisturbanceConfig(kind="zero", amplitude=0.0),
                   sensing=replace(cfg.sensing, quantise_link=False, quantise_torque=False)
                   if isinstance(cfg.sensing, SensingConfig) else cfg.sensing)


def closed_loop_matrix(cfg: RunConfig, name: str, true: PlantParams) -> np.ndarray:
    """Jacobian of the one-period closed-loop map at the origin (plant state first, then the controller's)."""
    lin = _linearisation_config(cfg)
    step = ControlStep(lin, name, quantise=False)
    if hasattr(step.law, "switching"):
        step.law.switching = False
    true = replace(true, a1=0.0, a2=0.0)
    plant = Plant(true, lin.period / lin.plant.substeps, lambda t: 0.0)
    T = lin.period
    delay = lin.sensing.delay_periods
    k_far = 10**6  # the law has passed its start-up (filters initialised)

    def f(z: np.ndarray) -> np.ndarray:
        x = tuple(float(v) for v in z[:4])
        step.load_state_vector([float(v) for v in z[4:]])
        u_prev = step.u_prev
        u = step(k_far, x[0])
        applied = u if delay == 0 else u_prev
        xn = plant.advance(x, 0.0, applied, T)
        return np.array([*xn, *step.state_vector()], dtype=float)

    step.law.load_state_vector([0.0] * len(step.law.state_vector()))
    n = 4 + len(step.state_vector())
    z0 = np.zeros(n)
    Jm = np.zeros((n, n))
    h = 1e-7
    for i in range(n):
        dz = np.zeros(n)
        dz[i] = h
        Jm[:, i] = (f(z0 + dz) - f(z0 - dz)) / (2 * h)
    return Jm


def _radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def check_controller(cfg: RunConfig, name: str) -> dict[str, Any]:
    """Observer radius, closed-loop radius at the nominal plant and at the worst +/-15 % corner, stable."""
    nominal = nominal_params(cfg)
    gains = observer_gains(cfg.controllers[name], nominal, cfg.period)
    obs = spectral_radius(nominal.coefficients(), cfg.period, gains)
    cl_nom = _radius(closed_loop_matrix(cfg, name, nominal))
    worst, worst_corner = -1.0, None
    for corner in corner_factors(CORNER_SPREAD):
        d = [float(v) for v in corner]
        r = _radius(closed_loop_matrix(cfg, name, nominal.perturbed(*d)))
        if r > worst or not np.isfinite(r):
            worst, worst_corner = r, d
    return {
        "kind": cfg.controllers[name].kind,
        "observer_radius": obs,
        "closed_loop_radius": {"nominal": cl_nom, "worst_corner": worst},
        "worst_corner": dict(zip(("I", "J", "K", "MgL"), worst_corner or [], strict=False)),
        "stable": bool(obs < 1.0 and cl_nom < 1.0 and worst < 1.0),
    }


def check(cfg: RunConfig) -> dict[str, Any]:
    return {"rate_hz": cfg.rate_hz, "controllers": {n: check_controller(cfg, n) for n in cfg.controllers}}
