"""One trial's evaluation: the two objectives on the true plant and the robustness constraints.

Objectives (both minimised): RMS e1 [rad] and the torque's total variation per second [N m/s], over the metrics
window, on the configured true plant (``plant.perturbation``) with the config's digital timing, as ``flexrt sim``
reports them. Constraints (feasible when every value is <= 0, Optuna's convention):

- the linearised check (:func:`flexrt.sim.stability.check_controller`): observer radius and the sampled closed
  loop's radius at the nominal plant and at the worst of the same +/- spread corners, each at most
  ``tune.max_radius``;
- the simulation: the true plant and each of the 16 corner plants (I, J, K, MgL at nominal x (1 +/- spread)) run
  without diverging and without the bounded instability of :mod:`flexrt.sim.instability` (a limit cycle at the
  torque clamp, a sustained oscillation, a growing error), counted;
- the margins R1-R5 of the config's ``margins:`` section (:mod:`flexrt.sim.robustness`; on by default, each one
  turned off by null there), each as its value (<= 0 when met).

A design that fails the linearised check or misses a margin is not simulated (it is infeasible whatever the
simulation says; the compiled check takes ~0.05 s, the margins ~0.4 s, the 17 plants' simulation ~0.4 s): its
objectives are +inf, which Optuna keeps, with the trial marked infeasible. The plants are one
:func:`~flexrt.sim.trial.run_trial` (plant 0 is the true plant, bit for bit what ``flexrt sim`` runs; the batch
is compiled from the one control step, :mod:`flexrt.sim.compiled`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from flexrt.config import RunConfig
from flexrt.sim.robustness import requirements
from flexrt.sim.stability import check_controller
from flexrt.sim.trial import run_trial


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
    # R1-R5 of margins: (flexrt.sim.robustness), <= 0 when met; NaN: not asked (or not evaluated: the check failed)
    R1: float = math.nan
    R2: float = math.nan
    R3: float = math.nan
    R4: float = math.nan
    R5: float = math.nan

    def constraint_items(self, asked: tuple[str, ...] = ()) -> list[tuple[str, float]]:
        """Optuna's constraints by name, each <= 0 when met: the radii, the divergences and the margins ``asked``
        (an unevaluated one counts as missed by 1)."""
        items = [("observer_radius", self.observer_radius - self.max_radius),
                 ("radius_nominal", self.radius_nominal - self.max_radius),
                 ("radius_worst", self.radius_worst - self.max_radius), ("diverged", float(self.diverged != 0))]
        for r in asked:
            v = getattr(self, r)
            items.append((r, 1.0 if math.isnan(v) else v))
        return items

    def constraints(self, asked: tuple[str, ...] = ()) -> list[float]:
        """Optuna's constraint values, each <= 0 when met."""
        return [v for _, v in self.constraint_items(asked)]

    @property
    def feasible(self) -> bool:
        asked = tuple(r for r in ("R1", "R2", "R3", "R4", "R5") if not math.isnan(getattr(self, r)))
        return all(c <= 0 for c in self.constraints(asked))

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def evaluate(cfg: RunConfig, name: str, spread: float, max_radius: float, duration: float | None = None,
             threads: int | None = None, gate: bool = True) -> Evaluation:
    """Controller ``name`` of ``cfg`` judged as described in the module docstring; ``duration`` [s] of
    simulation (default ``cfg.duration``; the metrics window is clipped to it); ``threads``: the plants' threads
    (1 when several worker processes share the CPUs). ``gate`` False: simulated whatever its margins (a reference
    design, whose figures are shown beside the front)."""
    report = check_controller(cfg, name, compiled=True, spread=spread)
    obs = float(report["observer_radius"])
    nom = float(report["closed_loop_radius"]["nominal"])
    worst = float(report["closed_loop_radius"]["worst_corner"])
    radii = np.array([obs, nom, worst])
    if not (np.all(np.isfinite(radii)) and np.all(radii <= max_radius)):
        return Evaluation(math.inf, math.inf, obs, nom, worst, -1, math.nan, max_radius)
    margins = {r.name: r.value for r in requirements(cfg, name)}
    if gate and any(v > 0.0 for v in margins.values()):
        return Evaluation(math.inf, math.inf, obs, nom, worst, -1, math.nan, max_radius, **margins)
    trial = run_trial(cfg, name, duration, spread, threads)
    rms_true, tv = float(trial.rms_e1[0]), float(trial.tv[0])
    bad = trial.unstable  # diverged, or bounded but not settling
    if bad[0] or not (math.isfinite(rms_true) and math.isfinite(tv)):  # unstable, or no sample in the window
        rms_true, tv = math.inf, math.inf
    corners = trial.rms_e1[1:][~bad[1:]]
    worst_rms = float(np.max(corners)) if corners.size else math.nan
    return Evaluation(rms_true, tv, obs, nom, worst, int(bad.sum()), worst_rms, max_radius, **margins)


def margins_used(cfg: RunConfig) -> list[str]:
    """What each asked requirement of ``margins:`` holds a design to (the report's record of them)."""
    from flexrt.sim.robustness import describe

    return describe(cfg.margins)


def asked_margins(cfg: RunConfig) -> tuple[str, ...]:
    """The requirements of R1-R5 the config's ``margins:`` section turns on (the study's constraint names)."""
    m = cfg.margins
    on = {"R1": m.gain_nominal is not None or m.gain_corners is not None, "R2": m.delay_periods is not None,
          "R3": m.min_damping is not None, "R4": m.wide_spread is not None, "R5": m.drive_train is not None}
    return tuple(k for k, v in on.items() if v)
