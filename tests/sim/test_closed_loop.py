"""Closed-loop simulation: its deterministic figures pinned, the section-5 reference, divergence, Monte Carlo,
check."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexrt.config import load_config
from flexrt.sim.closed_loop import simulate, simulate_batch
from flexrt.sim.metrics import trace_metrics
from flexrt.sim.montecarlo import run_monte_carlo
from flexrt.sim.stability import check

# The simulation is deterministic: the figures of config/default.yaml are pinned to what the code computes, to
# 1e-6 relative (ulp-level changes of an input move them by < 3e-7 here). A changed figure is a changed
# behaviour: if it is meant, update the pins here and the quoted figures (tests/sim/test_reference_figures.py).
PIN = 1e-6


def _pinned(m: dict, want: dict[str, float]) -> None:
    got = {k: m[k] for k in want}
    assert got == pytest.approx(want, rel=PIN)


def test_default_design_a_meets_section_7(default_metrics) -> None:
    """Design A under real drive timing (control-design.md section 7, an independent reproduction: 4.80 / 9.53
    mrad, 0.0950 N m, 2.45 N m/s). The observer is fed the torque the drive applies (low-passed, clamped, int16
    LSB, one period late); fed the unshaped law output instead, RMS e1 would be 4.556 mrad."""
    m = default_metrics["design_a"]
    assert not m["diverged"]
    _pinned(m, {
        "rms_e1": 4.816635e-3,  # rad
        "max_e1": 9.591429e-3,  # rad
        "rms_tau": 0.09499801,  # N m
        "tv_tau": 2.398675,  # N m/s
        "rms_err_x2": 1.008314e-2,  # rad/s
        "rms_err_x3": 1.244731e-3,  # rad
        "rms_err_x4": 1.733254e-2,  # rad/s
        "rms_err_lumped_d": 1.931942,  # rad/s^2
    })
    # the estimates are good: the lumped disturbance error is 6 % of its 31 rad/s^2 RMS
    assert m["rms_err_lumped_d"] < 0.1 * 31.2


def test_default_smc_baseline_is_clearly_worse(default_metrics) -> None:
    a, s = default_metrics["design_a"], default_metrics["smc"]
    assert not s["diverged"]
    _pinned(s, {
        "rms_e1": 2.859358e-2,
        "max_e1": 4.595007e-2,
        "rms_tau": 0.2187396,
        "tv_tau": 140.2199,
        "rms_err_x2": 1.081867e-2,
        "rms_err_x3": 1.237064e-3,
        "rms_err_x4": 2.745018e-2,
        "rms_err_lumped_d": 16.59585,
    })
    assert s["rms_e1"] > 3 * a["rms_e1"]
    assert s["tv_tau"] > 30 * a["tv_tau"]
    # no disturbance estimate in the law, and its chattering torque spoils the observer's
    assert s["rms_err_lumped_d"] > 5 * a["rms_err_lumped_d"]


def test_section_5_ideal_sensing_no_delay(section5_metrics) -> None:
    """control-design.md section 5, an independent reproduction: flexrt within 5 % of it (2.3 % for CFB-delta)."""
    cfb, smc = section5_metrics["cfb"], section5_metrics["smc"]
    assert cfb["rms_e1"] == pytest.approx(4.55e-3, rel=0.05)
    assert cfb["tv_tau"] == pytest.approx(0.15, rel=0.10)
    assert smc["rms_e1"] == pytest.approx(17.2e-3, rel=0.05)
    assert smc["tv_tau"] == pytest.approx(267.0, rel=0.10)


def test_true_states_diagnostic_runs(default_cfg) -> None:
    cc = dataclasses.replace(default_cfg.controllers["design_a"], true_states=True, predictor=False)
    cfg = dataclasses.replace(default_cfg, controllers={"diag": cc}, duration=3.0)
    m = trace_metrics(simulate(cfg, "diag"), (1.0, 3.0))
    assert not m["diverged"] and m["rms_e1"] < 0.02


def test_paper_run_diverges_and_is_reported(paper_runs) -> None:
    traces, metrics = paper_runs
    tr = traces["paper_cfb"]
    assert tr.diverged
    assert tr.diverged_at is not None and tr.diverged_at <= 0.005  # within a few samples
    m = metrics["paper_cfb"]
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
    # deterministic (seeded draw, one process): the small stand-in for the docs' 200-plant figures, pinned
    assert a["rms_e1"] == pytest.approx({"p5": 3.354210e-3, "p50": 3.520793e-3, "p95": 3.752037e-3,
                                         "max": 3.758129e-3}, rel=PIN)
    assert summary["controllers"]["smc"]["rms_e1"]["p50"] == pytest.approx(3.501079e-2, rel=PIN)


def test_monte_carlo_in_slices_over_threads_gives_the_same_bits(default_cfg) -> None:
    """The plants of both controllers in one queue of slices over 3 threads, and the progress counted as they end:
    every plant's RMS e1 the bits of one thread's run."""
    cfg = dataclasses.replace(default_cfg, duration=0.5, metrics=dataclasses.replace(default_cfg.metrics,
                                                                                      window=(0.1, 0.5)))
    _, one, _ = run_monte_carlo(cfg, 13, 0.15, seed=2, show_progress=False, workers=1)
    done: list[int] = []
    _, three, _ = run_monte_carlo(cfg, 13, 0.15, seed=2, workers=3, progress=done.append)
    assert list(three) == list(one) == list(cfg.controllers)
    for name in one:
        np.testing.assert_array_equal(three[name], one[name])
    assert sum(done) == 13 * len(cfg.controllers) and len(done) > len(cfg.controllers)


def test_monte_carlo_flags_divergence(root) -> None:
    cfg = load_config(root / "config" / "paper.yaml")
    cfg = dataclasses.replace(cfg, duration=0.2, controllers={"paper_cfb": cfg.controllers["paper_cfb"]},
                              metrics=dataclasses.replace(cfg.metrics, window=(0.0, 0.2)))
    summary, rms, _ = run_monte_carlo(cfg, 4, 0.15, seed=1, show_progress=False, workers=1)
    assert summary["controllers"]["paper_cfb"]["fraction_stable"] == 0.0
    assert np.all(np.isnan(rms["paper_cfb"]))


def test_a_cancelled_monte_carlo_starts_no_further_plants(default_cfg) -> None:
    import threading

    from flexrt.sim.closed_loop import batch_params
    from flexrt.sim.compiled import prepare, run_batches

    cfg = dataclasses.replace(default_cfg, duration=0.05)
    b = prepare(cfg, "design_a", batch_params(cfg, np.zeros((4, 4))), 50)
    cancel = threading.Event()
    cancel.set()
    run_batches([b], threads=2, cancel=cancel)
    assert np.all(np.isnan(b.e1[1:])) and np.all(np.isfinite(b.e1[0]))  # sample 0 only (run in prepare)
    run_batches([b], threads=2)
    assert np.all(np.isfinite(b.e1))
