"""One tuning trial: a controller on the configured true plant and the 16 corners of the +/- spread box.

A trial is what a gain search evaluates per candidate: the closed loop (at the config's rate, with its CAN
timing: delay, quantised link and torque) on 17 plants in one compiled batch
(:func:`~flexrt.sim.closed_loop.simulate_batch`). Plant 0 is the configured true plant (``plant.perturbation``),
plants 1..16 the corners around the nominal model, in the order of :func:`corner_factors` (the order
:func:`~flexrt.sim.stability.check_controller` visits them too). Per plant: RMS e1 [rad] over
``metrics.window``, the torque's total variation per second [N m/s] over the same window, divergence and the
``unstable`` verdict (:mod:`flexrt.sim.instability`: diverged, or bounded but not settling).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from flexrt.config import RunConfig
from flexrt.sim.closed_loop import BatchResult, simulate_batch
from flexrt.sim.instability import Instability, drive_clamp, judge
from flexrt.sim.metrics import batch_rms_e1, total_variation_rate

PARAMS = ("I", "J", "K", "MgL")


def corner_factors(spread: float = 0.15) -> np.ndarray:
    """(16, 4) relative deviations of I, J, K, MgL from nominal: every sign combination of +/- ``spread``."""
    return np.array([[s * spread for s in signs] for signs in itertools.product((-1.0, 1.0), repeat=4)])


def true_factors(cfg: RunConfig) -> np.ndarray:
    """(4,) the configured true plant's relative deviations (``plant.perturbation``; absent keys are 0)."""
    d = cfg.plant.perturbation
    return np.array([float(d.get(k, 0.0)) for k in PARAMS])


@dataclass
class TrialResult:
    """Per plant (index 0 the configured true plant, 1..16 the corners): the figures of one trial.

    ``rms_e1`` [rad] and ``tv`` [N m/s] are NaN for a diverged plant (or when the window holds no sample);
    ``unstable`` (diverged included) and its figures are ``verdict``'s.
    """

    name: str
    factors: np.ndarray  # (17, 4) relative deviations of I, J, K, MgL from nominal
    rms_e1: np.ndarray  # (17,) [rad]
    tv: np.ndarray  # (17,) [N m/s]
    diverged: np.ndarray  # (17,) bool
    diverged_at: np.ndarray  # (17,) [s], NaN when stable
    batch: BatchResult
    verdict: Instability

    @property
    def unstable(self) -> np.ndarray:
        """(17,) bool: diverged, or bounded but not settling."""
        return self.verdict.unstable

    @property
    def all_stable(self) -> bool:
        """No plant diverged nor is unstable."""
        return not bool(self.unstable.any())

    @property
    def worst_rms_e1(self) -> float:
        """The largest RMS e1 over the plants [rad]; inf if any diverged or is unstable."""
        return float(np.max(self.rms_e1)) if self.all_stable else float("inf")

    @property
    def worst_tv(self) -> float:
        """The largest torque TV rate over the plants [N m/s]; inf if any diverged or is unstable."""
        return float(np.max(self.tv)) if self.all_stable else float("inf")


def run_trial(cfg: RunConfig, name: str, duration: float | None = None, spread: float = 0.15,
              threads: int | None = None) -> TrialResult:
    """Controller ``name`` on the true plant and the 16 +/- ``spread`` corners for ``duration`` [s] (default
    ``cfg.duration``); metrics over ``cfg.metrics.window``. ``threads``: the plants' threads (default one per CPU;
    1 when several worker processes share the CPUs)."""
    factors = np.vstack([true_factors(cfg), corner_factors(spread)])
    b = simulate_batch(cfg, name, factors, duration, threads=threads)
    n = b.e1.shape[0]
    t = np.arange(n) / cfg.rate_hz
    lo, hi = cfg.metrics.window
    m = (t >= lo) & (t <= hi)
    if m.any():
        rms = batch_rms_e1(b.e1, t, cfg.metrics.window)
        span = float(t[m][-1] - t[m][0])
        tv = np.array([total_variation_rate(b.u[m, i], span) for i in range(factors.shape[0])])
    else:
        rms = tv = np.full(factors.shape[0], np.nan)
    tv[b.diverged] = np.nan
    rms[b.diverged] = np.nan
    verdict = judge(b.e1, b.u, t, cfg.metrics.window, drive_clamp(cfg), b.diverged)
    return TrialResult(name, factors, rms, tv, b.diverged, b.diverged_at, b, verdict)
