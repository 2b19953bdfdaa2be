"""A trial's judgement: the objectives are what ``flexrt sim`` reports for the true plant, the corner plants are
the 16 corners, and a design the linearised check refuses is infeasible without a simulation."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from flexrt.config import load_config
from flexrt.sim.closed_loop import simulate
from flexrt.sim.metrics import trace_metrics
from flexrt.sim.trial import corner_factors
from flexrt.tune.objective import evaluate


def test_the_objectives_are_flexrt_sims_figures_on_the_true_plant(tiny_config: Path) -> None:
    cfg = load_config(tiny_config)
    ev = evaluate(cfg, "design_a", 0.15, 0.995)
    m = trace_metrics(simulate(cfg, "design_a"), cfg.metrics.window)
    assert ev.rms_e1 == pytest.approx(m["rms_e1"], rel=1e-12) and ev.tv == pytest.approx(m["tv_tau"], rel=1e-12)
    assert ev.feasible and ev.diverged == 0 and 0 < ev.radius_worst < 0.995
    assert math.isfinite(ev.worst_corner_rms_e1)
    strict = evaluate(cfg, "design_a", 0.15, ev.radius_worst - 1e-4)  # the same design, a tighter margin
    assert not strict.feasible and strict.constraints()[2] > 0 and strict.diverged == -1


def test_the_paper_design_is_refused_by_the_linearised_check(root: Path) -> None:
    cfg = load_config(root / "config" / "tune-from-paper.yaml")
    cfg = dataclasses.replace(cfg, duration=0.1)
    ev = evaluate(cfg, "paper_delta", 0.15, 0.995)
    assert not ev.feasible and ev.radius_worst > 1.0 and ev.observer_radius > 1.0
    assert ev.rms_e1 == math.inf and ev.diverged == -1


def test_corner_factors_are_the_sixteen_corners() -> None:
    f = corner_factors(0.2)
    assert f.shape == (16, 4) and len({tuple(r) for r in f}) == 16 and np.all(np.abs(f) == 0.2)
