"""The Pareto front of a study and the point the user picks from it.

The front is the feasible complete trials that no other feasible trial beats on both objectives (RMS e1 and
torque TV, both minimised). Picks: ``min-e1`` (the front's smallest RMS e1), ``max-tv X`` (the smallest RMS e1
among the points with TV <= X N m/s), ``knee`` (the point nearest the ideal point, the front's best of each
objective, with both objectives scaled to [0, 1] over the front: the balanced compromise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexrt.errors import FlexrtError


class PickError(FlexrtError):
    """No point of the front fits the pick (no feasible trial yet, or none within the TV bound)."""

    exit_code = 1


@dataclass(frozen=True)
class Point:
    """One design of the study: its trial number, parameters, objectives (RMS e1 [rad], TV [N m/s]) and the
    figures of its evaluation (:class:`flexrt.tune.objective.Evaluation` as a dict)."""

    number: int
    params: dict[str, Any]
    rms_e1: float
    tv: float
    figures: dict[str, float]


def feasible_points(study: Any) -> list[Point]:
    """The study's complete trials whose constraints are all met."""
    from optuna.trial import TrialState

    out = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        figures = t.user_attrs.get("eval")
        if figures is None or t.values is None or not all(math.isfinite(v) for v in t.values):
            continue
        if t.constraints and all(c <= 0 for c in t.constraints.values()):
            out.append(Point(t.number, dict(t.params), float(t.values[0]), float(t.values[1]), figures))
    return out


def pareto(points: list[Point]) -> list[Point]:
    """The non-dominated points, by increasing RMS e1 (ties: by TV, then trial number)."""
    ordered = sorted(points, key=lambda p: (p.rms_e1, p.tv, p.number))
    front: list[Point] = []
    best_tv = math.inf
    for p in ordered:
        if p.tv < best_tv:
            front.append(p)
            best_tv = p.tv
    return front


def pick(front: list[Point], how: str, tv_max: float | None = None) -> Point:
    """The front's point for ``how`` (``knee``, ``min-e1``, ``max-tv`` with ``tv_max`` [N m/s])."""
    if not front:
        raise PickError("no feasible design in the study yet: run more trials, widen the tune: ranges, or relax "
                        "margins: (R1-R5, on by default)")
    if how == "min-e1":
        return front[0]
    if how == "max-tv":
        assert tv_max is not None
        within = [p for p in front if p.tv <= tv_max]
        if not within:
            raise PickError(f"--pick max-tv {tv_max:g}: no feasible design with TV <= {tv_max:g} N m/s "
                            f"(the smallest is {min(p.tv for p in front):.4g})")
        return within[0]
    e = np.array([[p.rms_e1, p.tv] for p in front])
    span = np.where(e.max(axis=0) > e.min(axis=0), e.max(axis=0) - e.min(axis=0), 1.0)
    scaled = (e - e.min(axis=0)) / span
    return front[int(np.argmin(np.hypot(scaled[:, 0], scaled[:, 1])))]


def rows(front: list[Point]) -> list[dict[str, Any]]:
    """One table row per front point: trial, objectives in mrad and N m/s, worst-corner figures, parameters."""
    out = []
    for p in front:
        row: dict[str, Any] = {"trial": p.number, "rms_e1_mrad": 1e3 * p.rms_e1, "tv_Nm_s": p.tv,
                               "radius_worst": p.figures["radius_worst"],
                               "observer_radius": p.figures["observer_radius"],
                               "worst_corner_rms_e1_mrad": 1e3 * p.figures["worst_corner_rms_e1"]}
        row.update(p.params)
        out.append(row)
    return out
