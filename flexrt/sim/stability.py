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
from flexrt.control.ilodesign import spectral_radius
from flexrt.control.runtime import ControlStep, observer_gains
from flexrt.model import delay as transport
from flexrt.model.build import make_plant, nominal_params, true_delay
from flexrt.model.plant import Plant, PlantParams
from flexrt.ops import SCALAR
from flexrt.sim.compiled import MAX_LINES, map_source, runner
from flexrt.sim.trace_ops import TRACE
from flexrt.sim.tracing import Program, Trace, TraceTooLong
from flexrt.sim.trial import corner_factors

CORNER_SPREAD = 0.15
K_FAR = 10**6  # the sample the map is taken at: the law has passed its start-up (filters initialised)


def _linearisation_config(cfg: RunConfig) -> RunConfig:
    plant = replace(cfg.plant, a1=0.0, a2=0.0, initial_state=(0.0, 0.0, 0.0, 0.0), encoder_noise=0.0)
    return replace(cfg, plant=plant, reference=ReferenceConfig(kind="sine", amplitude=0.0),
                   disturbance=DisturbanceConfig(kind="zero", amplitude=0.0),
                   sensing=replace(cfg.sensing, quantise_link=False, quantise_torque=False)
                   if isinstance(cfg.sensing, SensingConfig) else cfg.sensing)


def _one_period(step: ControlStep, plant: Plant, z: list[Any], cfg: RunConfig) -> list[Any]:
    """The closed-loop map over one period: (plant state, the past commands a true delay reads, if any, controller
    state) at t_k -> at t_{k+1}. The plant is the configured true plant (its torque gain and modes), the delay the
    true one (``plant.delay_periods``; the designed one reads the step's own last command)."""
    nx, nh = plant.n_states, _history(cfg)
    x = tuple(z[:nx])
    step.load_state_vector(list(z[nx + nh:]))
    u_prev = step.u_prev
    u = step(K_FAR, x[0], motor=x[2]) if step.uses_motor else step(K_FAR, x[0])
    d = true_delay(cfg)
    if d is None:
        xn = plant.advance(x, 0.0, u if cfg.sensing.delay_periods == 0 else u_prev, cfg.period)
        return [*xn, *step.state_vector()]
    held, history = transport.pieces(d, list(z[nx:nx + nh]), u, cfg.period)
    return [*plant.advance_held(x, 0.0, held), *history, *step.state_vector()]


def _history(cfg: RunConfig) -> int:
    d = true_delay(cfg)
    return 0 if d is None else transport.history_length(d)


def linearised_step(cfg: RunConfig, name: str, ops: Any) -> tuple[RunConfig, ControlStep]:
    lin = _linearisation_config(cfg)
    step = ControlStep(lin, name, quantise=False, ops=ops)
    if hasattr(step.law, "switching"):
        step.law.switching = False
    step.law.load_state_vector([0.0] * len(step.law.state_vector()))
    return lin, step


def _points(n: int) -> tuple[np.ndarray, float]:
    """The 2n points of the central differences about the origin: +h e_i then -h e_i, for each i."""
    h = 1e-7
    z0 = np.zeros(n)
    rows = []
    for i in range(n):
        dz = np.zeros(n)
        dz[i] = h
        rows += [z0 + dz, z0 - dz]
    return np.array(rows), h


def _jacobian(images: np.ndarray, h: float) -> np.ndarray:
    """Central differences from the images of :func:`_points` (rows +h e_i, -h e_i, ...)."""
    n = images.shape[1]
    Jm = np.zeros((n, n))
    for i in range(n):
        Jm[:, i] = (images[2 * i] - images[2 * i + 1]) / (2 * h)
    return Jm


def closed_loop_matrix(cfg: RunConfig, name: str, true: PlantParams) -> np.ndarray:
    """Jacobian of the one-period closed-loop map at the origin (plant state first, then the controller's), by
    the scalar code (:func:`closed_loop_matrices` computes the same bits compiled)."""
    lin, step = linearised_step(cfg, name, SCALAR)
    plant = make_plant(lin, replace(true, a1=0.0, a2=0.0))
    Z, h = _points(plant.n_states + _history(lin) + len(step.state_vector()))
    images = np.array([_one_period(step, plant, [float(v) for v in z], lin) for z in Z], dtype=float)
    return _jacobian(images, h)


def closed_loop_matrices(cfg: RunConfig, name: str, trues: list[PlantParams]) -> list[np.ndarray]:
    """:func:`closed_loop_matrix` for each true plant, the one-period map traced once and compiled
    (:mod:`flexrt.sim.compiled`): the same bits, at a fraction of the cost."""
    lin, step = linearised_step(cfg, name, TRACE)
    program = Program()
    tr = Trace(program, 0)
    tr.max_lines = MAX_LINES
    P = [tr.load(f"P[{j}]") for j in range(4)]
    plant = make_plant(lin, replace(trues[0], a1=0.0, a2=0.0), TRACE, I=P[0], J=P[1], K=P[2], mgl=P[3])
    # (the friction shape c1..c3 is every plant's: perturbed keeps it)
    n = plant.n_states + _history(lin) + len(step.state_vector())
    zn = _one_period(step, plant, [tr.load(f"z[{j}]") for j in range(n)], lin)
    tr.lines.extend(f"zn[{j}] = {tr.operand(v)}" for j, v in enumerate(zn))
    Z, h = _points(n)
    params = np.repeat(np.array([[t.I, t.J, t.K, t.mgl] for t in trues], dtype=float), len(Z), axis=0)
    points = np.ascontiguousarray(np.tile(Z, (len(trues), 1)))
    out = np.empty_like(points)
    runner(map_source(tr))(params, points, np.array(program.consts or [0.0]), out)
    return [_jacobian(out[i * len(Z):(i + 1) * len(Z)], h) for i in range(len(trues))]


def _radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def check_controller(cfg: RunConfig, name: str, compiled: bool = False,
                     spread: float = CORNER_SPREAD) -> dict[str, Any]:
    """Observer radius, closed-loop radius at the nominal plant and at the worst +/-``spread`` corner (``flexrt
    check``: 15 %; a tuner judges at its own ``tune.spread``), stable.

    ``compiled``: the 17 Jacobians by :func:`closed_loop_matrices` (the same bits, ~15x less CPU once the structure
    is compiled; a first compile of a structure costs seconds, so a one-off check stays scalar). A tuner's trials
    share one structure and want it."""
    nominal = nominal_params(cfg)
    gains = observer_gains(cfg.controllers[name], nominal, cfg.period)
    obs = spectral_radius(nominal.coefficients(), cfg.period, gains)
    corners = [[float(v) for v in corner] for corner in corner_factors(spread)]
    trues = [nominal, *(nominal.perturbed(*d) for d in corners)]
    try:
        mats = closed_loop_matrices(cfg, name, trues) if compiled else None
    except TraceTooLong:  # too long to be worth compiling (many RK4 substeps)
        mats = None
    if mats is None:
        mats = [closed_loop_matrix(cfg, name, t) for t in trues]
    cl_nom = _radius(mats[0])
    worst, worst_corner = -1.0, None
    for d, M in zip(corners, mats[1:], strict=True):
        r = _radius(M)
        if r > worst or not np.isfinite(r):
            worst, worst_corner = r, d
    return {
        "kind": cfg.controllers[name].kind,
        "observer_radius": obs,
        "closed_loop_radius": {"nominal": cl_nom, "worst_corner": worst},
        "worst_corner": dict(zip(("I", "J", "K", "MgL"), worst_corner or [], strict=False)),
        "stable": bool(obs < 1.0 and cl_nom < 1.0 and worst < 1.0),
    }


def check(cfg: RunConfig, margins: bool = True) -> dict[str, Any]:
    """``flexrt check``'s report: every controller's radii and, with ``margins``, its margins
    (:func:`flexrt.sim.margins_report.controller_margins`), R1-R5 of the config's ``margins:`` and the nonlinear
    cross-check (:func:`flexrt.sim.margins_report.simulated`)."""
    out: dict[str, Any] = {"rate_hz": cfg.rate_hz, "controllers": {}}
    for name in cfg.controllers:
        r = check_controller(cfg, name)
        if margins:
            from flexrt.sim.margins_report import controller_margins, simulated  # imports this module

            r.update(controller_margins(cfg, name))
            r["simulated"] = simulated(cfg, name)
        out["controllers"][name] = r
    return out
