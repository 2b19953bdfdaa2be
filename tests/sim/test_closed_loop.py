"""Closed-loop simulation against the reference figures of control-design.md, divergence, Monte Carlo, check."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexrt.config import from_mapping, load_config
from flexrt.sim.closed_loop import simulate, simulate_batch
from flexrt.sim.metrics import trace_metrics
from flexrt.sim.montecarlo import run_monte_carlo
from flexrt.sim.stability import check


@pytest.fixture(scope="module")
def default_cfg(root):
    return load_config(root / "config" / "default.yaml")


@pytest.fixture(scope="module")
def default_metrics(default_cfg):
    return {n: trace_metrics(simulate(default_cfg, n), default_cfg.metrics.window) for n in default_cfg.controllers}


def test_default_design_a_meets_section_7(default_metrics) -> None:
    m = default_metrics["design_a"]
    assert not m["diverged"]
    assert m["rms_e1"] == pytest.approx(4.80e-3, rel=0.10)
    assert m["max_e1"] == pytest.approx(9.53e-3, rel=0.10)
    assert m["rms_tau"] == pytest.approx(0.0950, rel=0.10)
    assert m["tv_tau"] == pytest.approx(2.45, rel=0.10)
    # the estimates are good: lumped disturbance error well below its ~100 rad/s^2 scale
    assert m["rms_err_x3"] < 5e-3


def test_default_smc_baseline_is_clearly_worse(default_metrics) -> None:
    a, s = default_metrics["design_a"], default_metrics["smc"]
    assert not s["diverged"]
    assert s["rms_e1"] > 3 * a["rms_e1"]
    assert s["tv_tau"] > 30 * a["tv_tau"]


def test_section_5_ideal_sensing_no_delay(root) -> None:
    cfg = from_mapping({
        "sensing": {"delay_periods": 0, "quantise_link": False, "quantise_torque": False},
        "controllers": {
            "cfb": {"kind": "cfb_delta", "filter": {"wn": 600.0},
                    "observer": {"delay_aware": True, "design": {"pattern": "coincident", "radius": 1300.0}}},
            "smc": {"kind": "smc_backstepping",
                    "observer": {"delay_aware": True, "design": {"pattern": "coincident", "radius": 1300.0}}},
        },
    })
    cfb = trace_metrics(simulate(cfg, "cfb"), cfg.metrics.window)
    assert cfb["rms_e1"] == pytest.approx(4.55e-3, rel=0.05)
    assert cfb["tv_tau"] == pytest.approx(0.15, rel=0.10)
    smc = trace_metrics(simulate(cfg, "smc"), cfg.metrics.window)
    assert smc["rms_e1"] == pytest.approx(17.2e-3, rel=0.05)
    assert smc["tv_tau"] == pytest.approx(267.0, rel=0.10)


def test_true_states_diagnostic_runs(default_cfg) -> None:
    cc = dataclasses.replace(default_cfg.controllers["design_a"], true_states=True, predictor=False)
    cfg = dataclasses.replace(default_cfg, controllers={"diag": cc}, duration=3.0)
    m = trace_metrics(simulate(cfg, "diag"), (1.0, 3.0))
    assert not m["diverged"] and m["rms_e1"] < 0.02


def test_paper_run_diverges_and_is_reported(root) -> None:
    cfg = load_config(root / "config" / "paper.yaml")
    tr = simulate(cfg, "paper_cfb")
    assert tr.diverged
    assert tr.diverged_at is not None and tr.diverged_at <= 0.005  # within a few samples
    m = trace_metrics(tr, cfg.metrics.window)
    assert m["diverged"] and m["rms_e1"] is None


def test_check_reports_paper_unstable_and_default_stable(root) -> None:
    paper = check(load_config(root / "config" / "paper.yaml"))["controllers"]
    assert paper["paper_cfb"]["observer_radius"] > 1.0
    assert paper["paper_cfb"]["closed_loop_radius"]["nominal"] > 1.0
    assert not paper["paper_cfb"]["stable"]
    default = check(load_config(root / "config" / "default.yaml"))["controllers"]
    a = default["design_a"]
    assert a["stable"] and a["observer_radius"] < 1.0
    assert a["closed_loop_radius"]["nominal"] < a["closed_loop_radius"]["worst_corner"] < 1.0


def test_batch_equals_single_simulation_exactly(default_cfg) -> None:
    cfg = dataclasses.replace(default_cfg, duration=1.0)
    corner = np.array([[0.15, -0.15, -0.15, 0.15], [0.0, 0.0, 0.0, 0.0]])
    for name in cfg.controllers:
        b = simulate_batch(cfg, name, corner)
        tr = simulate(cfg, name)
        np.testing.assert_array_equal(b.e1[:, 0], tr["q1"] - tr["r"])
        np.testing.assert_array_equal(b.u[:, 0], tr["u"])


def test_monte_carlo_small(default_cfg) -> None:
    cfg = dataclasses.replace(default_cfg, duration=3.0, metrics=dataclasses.replace(default_cfg.metrics,
                                                                                      window=(1.0, 3.0)))
    summary, rms, factors = run_monte_carlo(cfg, 12, 0.15, seed=4, show_progress=False, workers=1)
    assert factors.shape == (12, 4) and np.all(np.abs(factors) <= 0.15)
    a = summary["controllers"]["design_a"]
    assert a["fraction_stable"] == 1.0
    assert a["rms_e1"]["p5"] <= a["rms_e1"]["p50"] <= a["rms_e1"]["p95"] <= a["rms_e1"]["max"] < 0.01
    assert summary["controllers"]["smc"]["rms_e1"]["p50"] > a["rms_e1"]["p50"]


def test_monte_carlo_flags_divergence(root) -> None:
    cfg = load_config(root / "config" / "paper.yaml")
    cfg = dataclasses.replace(cfg, duration=0.2, controllers={"paper_cfb": cfg.controllers["paper_cfb"]},
                              metrics=dataclasses.replace(cfg.metrics, window=(0.0, 0.2)))
    summary, rms, _ = run_monte_carlo(cfg, 4, 0.15, seed=1, show_progress=False, workers=1)
    assert summary["controllers"]["paper_cfb"]["fraction_stable"] == 0.0
    assert np.all(np.isnan(rms["paper_cfb"]))
