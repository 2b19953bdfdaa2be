"""Closed-loop simulation with a CAN drive's digital timing.

At t_k the link encoder is sampled (floor-quantised counts); the torque computed from it acts from t_{k+1}
(``sensing.delay_periods = 1``) or at once (0), held over the period; the plant is integrated by RK4 substeps.
t_k = k T, or off the grid by the latch jitter ``sensing.latch_jitter`` (:mod:`flexrt.sim.sampling`).
The same loop runs one plant with floats or N plants with numpy arrays (Monte Carlo), with the very same
:class:`~flexrt.control.runtime.ControlStep` and :class:`~flexrt.model.plant.Plant`. Runs are deterministic:
the same config gives the same bits, and a sync-clock bench run equals :func:`simulate` sample for sample
(``tests/app/test_bench_equals_sim.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.control.divergence import beyond_bounds
from flexrt.control.runtime import ControlStep
from flexrt.model import delay as transport
from flexrt.model.build import encoder_noise, make_plant, nominal_params, true_delay
from flexrt.model.plant import Plant, PlantParams, friction
from flexrt.ops import ARRAY, SCALAR
from flexrt.sim.sampling import sample_offsets

TRACE_FIELDS = ("t", "r", "y", "q1", "dq1", "q2", "dq2", "xh1", "xh2", "xh3", "xh4", "u", "u_law",
                "d_lumped", "d_lumped_hat")
TRACE_DOCS = {"t": "[s] k T", "r": "[rad] reference", "y": "[rad] link angle the controller read",
              "q1": "[rad] true motor angle", "dq1": "[rad/s] true motor rate", "q2": "[rad] true link angle",
              "dq2": "[rad/s] true link rate", "xh1": "[rad] estimate of q1", "xh2": "[rad/s] estimate of dq1",
              "xh3": "[rad] estimate of q2", "xh4": "[rad/s] estimate of dq2",
              "u": "[N m] torque command", "u_law": "[N m] unshaped law output",
              "d_lumped": "[rad/s^2] true lumped disturbance", "d_lumped_hat": "[rad/s^2] its estimate"}


@dataclass
class Trace:
    """Per-sample signals of one controller's run (SI units). Rows past ``n`` are unused (diverged early).

    Row k is sample k: ``t`` = k T [s]; ``r`` reference [rad]; ``y`` the link angle the controller read [rad];
    ``q1 .. dq2`` the true state at t_k; ``xh1 .. xh4`` the estimate of x(t_k) before the sample's update;
    ``u`` the torque command computed at t_k (it acts from t_{k+delay}) and ``u_law`` the unshaped law output
    [N m]; ``d_lumped`` / ``d_lumped_hat`` the true and estimated d2 + (I/J) d1 [rad/s^2].
    """

    name: str
    kind: str
    data: dict[str, np.ndarray]
    n: int
    diverged: bool = False
    diverged_at: float | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key][: self.n]


def true_disturbances(plant: Plant, nominal: PlantParams, x: tuple[Any, ...], t: float, u: Any) -> tuple[Any, Any]:
    """True (d1, d2) of eq. 5 [rad/s^2]: the true plant's accelerations minus the nominal model's."""
    c = nominal.coefficients()
    q1, w1, q2, w2 = x[:4]  # the modes' states, if any, follow
    acc1, acc2 = plant.accelerations(x, t, u)
    f = friction(w2, nominal, plant.ops)
    d1 = acc1 - (c.a21 * q1 + c.a22 * plant.ops.sin(q1) + c.a23 * q2)
    d2 = acc2 - (c.a41 * q1 + c.a42 * q2 + c.b41 * (u + f))
    return d1, d2


def sensed(scaling: Any, x: tuple[Any, ...], quantise: bool, motor: bool, noise: tuple[Any, Any] | None,
           ops: Any = SCALAR) -> tuple[Any, Any]:
    """(link angle, motor angle or None) [rad] that the controller reads of the true state ``x``: the encoders'
    ``noise`` [counts] added (None: none), floor-quantised when ``quantise``."""
    q1, q2 = x[0], x[2]
    if noise is not None:
        q1 = q1 + noise[0] * scaling.link_rad(1.0)
        q2 = q2 + noise[1] * scaling.motor_rad(1.0)
    y = scaling.quantise_link(q1, ops) if quantise else q1
    if not motor:
        return y, None
    return y, (scaling.quantise_motor(q2, ops) if quantise else q2)


def _diverged(x: tuple[Any, ...], xh: tuple[Any, ...], u: Any, cfg: RunConfig, ops: Any) -> Any:
    """The true plant or the controller's estimates beyond the sane bounds, or the law output (beyond_bounds)."""
    return beyond_bounds(x, u, cfg.divergence, ops) | beyond_bounds(xh, u, cfg.divergence, ops)


def simulate(cfg: RunConfig, name: str, duration: float | None = None) -> Trace:
    """One controller on the configured true plant for ``duration`` [s] (default ``cfg.duration``).

    Stops (diverged = True, diverged_at = t_k) at the first sample where the true state, the estimate or the law
    output leaves the config's ``divergence`` bounds or is not finite; never raises for a diverging loop.
    """
    cc = cfg.controllers[name]
    step = ControlStep(cfg, name, quantise=cfg.sensing.quantise_torque)
    plant = make_plant(cfg)
    nominal = nominal_params(cfg)
    scaling = step.scaling
    T = cfg.period
    n = int(round((duration if duration is not None else cfg.duration) * cfg.rate_hz))
    data = {f: np.full(n, np.nan) for f in TRACE_FIELDS}
    cols = [data[f] for f in TRACE_FIELDS]
    x = plant.initial(cfg.plant.initial_state)
    quantise_link = cfg.sensing.quantise_link
    delay = cfg.sensing.delay_periods
    line = None if (d_true := true_delay(cfg)) is None else transport.DelayLine(d_true)
    noise = encoder_noise(cfg)
    u_prev = 0.0
    step.reset(start_reading(cfg, scaling, x[0]))  # control starts where the arm reads, as on the bus
    ref = step.reference
    diag = cc.true_states
    ratio = nominal.I / nominal.J
    offsets, given = (a.tolist() for a in sample_offsets(cfg, n))  # the jitter played, the stamps told (0: k T)
    for k in range(n):
        t = k * T + offsets[k]  # the sample's real instant
        step.sample_offset = given[k]
        y, ym = sensed(scaling, x, quantise_link, step.uses_motor, None if noise is None else noise.at(k))
        # d2 depends on the torque acting (its Delta b41 tau_u term): with delay 0 that is the command being
        # computed, so the diagnostic gets the value at the previous command (the trace the exact one)
        d1, d2 = true_disturbances(plant, nominal, x, t, u_prev)
        u = step(k, y, x if diag else None, (d1, d2) if diag else None, ym)
        applied = u if delay == 0 else u_prev
        if delay == 0:
            d1, d2 = true_disturbances(plant, nominal, x, t, applied)
        xh = step.xhat
        row = (t, ref(t)[0], y, x[0], x[1], x[2], x[3], xh[0], xh[1], xh[2], xh[3], u, step.u_law,
               d2 + ratio * d1, step.dhat)
        for col, v in zip(cols, row, strict=True):
            col[k] = v
        if _diverged(x, xh, step.u_law, cfg, SCALAR):
            return Trace(name, cc.kind, data, k + 1, True, t)
        Tk = T if k + 1 >= n else T + (offsets[k + 1] - offsets[k])
        x = plant.advance(x, t, applied, Tk) if line is None else plant.advance_held(x, t, line.period(u, Tk))
        u_prev = u
    return Trace(name, cc.kind, data, n)


@dataclass
class BatchResult:
    """Vectorised runs of one controller on N plants: e1 and u per sample and plant, divergence per plant.

    Plant i's columns are :func:`simulate`'s on that plant (to the bit for the configured true plant, which the
    tests check) until it diverges; a diverged plant's e1 column is NaN throughout.
    """

    name: str
    e1: np.ndarray  # (steps, N) [rad]
    u: np.ndarray  # (steps, N) [N m]
    diverged: np.ndarray  # (N,) bool
    diverged_at: np.ndarray  # (N,) [s], nan when stable


def initial_control_step(cfg: RunConfig, name: str, ops: Any = SCALAR) -> ControlStep:
    """The control step of a batch run, reset for a start at the configured initial link angle (as on the bus)."""
    step = ControlStep(cfg, name, quantise=cfg.sensing.quantise_torque, ops=ops)
    reset_batch_step(step, cfg)
    return step


def start_reading(cfg: RunConfig, scaling: Any, q0: float) -> float:
    """The link angle [rad] control starts from (``ControlStep.reset(y0)``) with the arm at ``q0`` [rad]: sample 0's
    reading, its encoder noise included, as the master's first control cycle resets the step from that very sample."""
    noise = encoder_noise(cfg)
    y, _ = sensed(scaling, (q0, 0.0, 0.0, 0.0), cfg.sensing.quantise_link, False,
                  None if noise is None else noise.at(0))
    return y


def reset_batch_step(step: ControlStep, cfg: RunConfig) -> None:
    """Reset ``step`` for a start at the configured initial link angle, as :func:`simulate` does."""
    q0 = float(cfg.plant.initial_state[0])  # every plant starts there (sample 0's noise too): one y0 for all
    step.reset(start_reading(cfg, step.scaling, q0))


def history_length(cfg: RunConfig) -> int:
    """The past commands a batch period carries in its state: the previous one, or those a true delay reads."""
    d = true_delay(cfg)
    return 1 if d is None else transport.history_length(d)


def batch_period(step: ControlStep, plant: Plant, cfg: RunConfig, k: Any, x: tuple[Any, ...], history: list[Any],
                 ops: Any, noise: Any = None) -> tuple[tuple[Any, ...], list[Any], Any, Any, Any]:
    """One period k of the batch closed loop: sample, control, check, integrate.

    ``history``: the past commands (:func:`history_length` of them, oldest first; the designed timing keeps one,
    u_{k-1}); ``noise``: the encoders' noise as a function of time (None: none). Returns (the plant state at
    t_{k+1}, the history for period k+1, the command u computed at t_k, e1 = q1 - r at t_k, diverged at t_k).
    :mod:`flexrt.sim.compiled` traces it (``ops`` = TRACE) and compiles the trace; the same steps as
    :func:`simulate`'s loop, without its diagnostics.
    """
    T = cfg.period
    t = k * T
    y, ym = sensed(step.scaling, x, cfg.sensing.quantise_link, step.uses_motor, None if noise is None else noise(t),
                   ops)
    u = step(k, y, motor=ym) if step.uses_motor else step(k, y)  # both encoders: the motor angle too (0x6064)
    e1 = x[0] - step.reference(t)[0]
    bad = _diverged(x, step.xhat, step.u_law, cfg, ops)
    d = true_delay(cfg)
    if d is None:
        applied = u if cfg.sensing.delay_periods == 0 else history[-1]
        return plant.advance(x, t, applied, T), [u], u, e1, bad
    held, history = transport.pieces(d, history, u, T)
    return plant.advance_held(x, t, held), history, u, e1, bad


def batch_params(cfg: RunConfig, factors: np.ndarray) -> np.ndarray:
    """(N, 4) true I, J, K, MgL [SI] of the plants whose relative deviations from nominal are ``factors``: row i
    is ``nominal_params(cfg).perturbed(*factors[i])``'s, to the bit (M g L from the perturbed mass)."""
    p = nominal_params(cfg)
    f = np.asarray(factors, dtype=float).reshape(-1, 4)
    return np.stack([p.I * (1 + f[:, 0]), p.J * (1 + f[:, 1]), p.K * (1 + f[:, 2]),
                     p.M * (1 + f[:, 3]) * p.g * p.L], axis=1)


def simulate_batch(cfg: RunConfig, name: str, factors: np.ndarray, duration: float | None = None,
                   progress: Callable[[int], None] | None = None, threads: int | None = None) -> BatchResult:
    """N true plants at once: ``factors`` (N, 4) are relative deviations of I, J, K, MgL from nominal.

    Compiled (:mod:`flexrt.sim.compiled`): the plants run in ``threads`` parallel threads (default: one per CPU
    this process may use). A diverged plant stops at the
    sample it diverged at; its e1 column is NaN throughout, its u column NaN after that sample. ``progress(steps)``
    is called once, with the samples of the run, when it is done.
    """
    from flexrt.sim.compiled import run  # imports this module
    from flexrt.sim.tracing import TraceTooLong

    n = int(round((duration if duration is not None else cfg.duration) * cfg.rate_hz))
    params = batch_params(cfg, factors)
    try:
        e1, uu, div_k = run(cfg, name, params, n, threads)
    except TraceTooLong:  # compiling would cost more than it saves (many RK4 substeps): the numpy loop
        with np.errstate(over="ignore", invalid="ignore"):
            e1, uu, div_k = _batch_numpy(cfg, name, params, n)
    if progress is not None:
        progress(n)
    return batch_result(cfg, name, e1, uu, div_k)


def batch_result(cfg: RunConfig, name: str, e1: np.ndarray, uu: np.ndarray, div_k: np.ndarray) -> BatchResult:
    """The :class:`BatchResult` of a batch's arrays (the sample each plant diverged at, -1: stable); a diverged
    plant's e1 column is set to NaN throughout."""
    diverged = div_k >= 0
    diverged_at = np.where(diverged, div_k * cfg.period, np.nan)
    e1[:, diverged] = np.nan
    return BatchResult(name, e1, uu, diverged, diverged_at)


def _batch_numpy(cfg: RunConfig, name: str, params: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """:func:`batch_period` on numpy arrays (one entry per plant), for a period too long to compile. The same
    code; numpy's vectorised sin/tanh may differ from the C library's in the last bit, so columns agree with
    :func:`simulate` to rounding. Diverged plants are parked at rest; their columns are NaN from then on."""
    N = params.shape[0]
    zeros = np.zeros(N)
    step = initial_control_step(cfg, name, ARRAY)
    step.observer.reset(tuple(zeros + v for v in step.observer.xh))
    step.u_prev, step.u_f = zeros.copy(), zeros.copy()
    plant = make_plant(cfg, ops=ARRAY, I=params[:, 0], J=params[:, 1], K=params[:, 2], mgl=params[:, 3])
    x: tuple[Any, ...] = tuple(zeros + v for v in plant.initial(cfg.plant.initial_state))
    history: list[Any] = [zeros] * history_length(cfg)
    noise = encoder_noise(cfg)
    e1, uu = np.full((n, N), np.nan), np.full((n, N), np.nan)
    div_k = np.full(N, -1, dtype=np.int64)
    alive = np.ones(N, dtype=bool)
    for k in range(n):
        x, history, u, e, bad = batch_period(step, plant, cfg, k, x, history, ARRAY, noise)
        e1[k, alive], uu[k, alive] = e[alive], u[alive]
        new = bad & alive
        if new.any():
            div_k[new] = k
            alive &= ~new
            dead = ~alive  # park at rest so they cannot overflow
            x = tuple(np.where(dead, 0.0, v) for v in x)
            step.load_state_vector([np.where(dead, 0.0, v) for v in step.state_vector()])
            history = [np.where(dead, 0.0, v) for v in history]
            step.u_prev = np.where(dead, 0.0, step.u_prev)
    return e1, uu, div_k
