"""One trial's evaluation: the two objectives on the true plant and the robustness constraints.

Objectives (both minimised): RMS e1 [rad] and the torque's total variation per second [N m/s], over the metrics
window, on the configured true plant (``plant.perturbation``) with the config's digital timing, as ``flexrt sim``
reports them. Constraints (feasible when every value is <= 0, Optuna's convention):

- the linearised check (:func:`flexrt.sim.stability.check_controller`): observer radius and the sampled closed
  loop's radius at the nominal plant and at the worst corner, each at most ``tune.max_radius``;
- the simulation: the true plant and each of the 16 corner plants (I, J, K, MgL at nominal x (1 +/- spread)) run
  without diverging, counted.

A design that fails the linearised check is not simulated (it is infeasible whatever the simulation says; the
check takes ~0.1 s, a simulation seconds): its objectives are +inf, which Optuna keeps, with the trial marked
infeasible. The plants run in one vectorised :func:`~flexrt.sim.closed_loop.simulate_batch` (plant 0 is the true
plant, bit for bit what ``flexrt sim`` runs).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass

import numpy as np

from flexrt.config import RunConfig
from flexrt.sim.closed_loop import simulate_batch
from flexrt.sim.metrics import batch_rms_e1, total_variation_rate
from flexrt.sim.stability import check_controller

AXES = ("I", "J", "K", "MgL")


@dataclass(frozen=True)
class Evaluation:
    """A design's figures. ``rms_e1`` [rad] and ``tv`` [N m/s] on the true plant (inf: not simulated or
    diverged); radii of the linearised check; ``diverged``: plants of the 17 that diverged (-1: not simulated);
    ``worst_corner_rms_e1`` [rad] over the corners that did not diverge (nan: none, or not simulated)."""

    rms_e1: float
    tv: float
    observer_radius: float
    radius_nominal: float
    radius_worst: float
    diverged: int
    worst_corner_rms_e1: float
    max_radius: float

    def constraints(self) -> list[float]:
        """Optuna's constraint values, each <= 0 when met."""
        return [self.observer_radius - self.max_radius, self.radius_nominal - self.max_radius,
                self.radius_worst - self.max_radius, float(self.diverged != 0)]

    @property
    def feasible(self) -> bool:
        return all(c <= 0 for c in self.constraints())

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def corner_factors(spread: float = 0.15) -> np.ndarray:
    """(16, 4): every corner of the box I, J, K, MgL at nominal x (1 +/- spread)."""
    return np.array([[s * spread for s in signs] for signs in itertools.product((-1.0, 1.0), repeat=4)])


def true_factors(cfg: RunConfig) -> np.ndarray:
    """(1, 4): the configured true plant's deviations of I, J, K, MgL."""
    return np.array([[cfg.plant.perturbation.get(a, 0.0) for a in AXES]])


def evaluate(cfg: RunConfig, name: str, spread: float, max_radius: float, duration: float | None = None) -> Evaluation:
    """Controller ``name`` of ``cfg`` judged as described in the module docstring; ``duration`` [s] of
    simulation (default ``cfg.duration``; the metrics window is clipped to it)."""
    report = check_controller(cfg, name)
    obs = float(report["observer_radius"])
    nom = float(report["closed_loop_radius"]["nominal"])
    worst = float(report["closed_loop_radius"]["worst_corner"])
    radii = np.array([obs, nom, worst])
    if not (np.all(np.isfinite(radii)) and np.all(radii <= max_radius)):
        return Evaluation(math.inf, math.inf, obs, nom, worst, -1, math.nan, max_radius)
    factors = np.vstack([true_factors(cfg), corner_factors(spread)])
    res = simulate_batch(cfg, name, factors, duration)
    steps = res.e1.shape[0]
    t = np.arange(steps) * cfg.period
    window = cfg.metrics.window
    rms = batch_rms_e1(res.e1, t, window)
    m = (t >= window[0]) & (t <= window[1])
    if res.diverged[0] or m.sum() < 2:
        rms_true, tv = math.inf, math.inf
    else:
        rms_true = float(rms[0])
        tv = total_variation_rate(res.u[m, 0], float(t[m][-1] - t[m][0]))
    corners = rms[1:][~res.diverged[1:]]
    worst_rms = float(np.max(corners)) if corners.size else math.nan
    return Evaluation(rms_true, tv, obs, nom, worst, int(res.diverged.sum()), worst_rms, max_radius)
