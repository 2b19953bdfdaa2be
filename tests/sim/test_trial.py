"""The compiled batch and the tuning trial: every plant's columns are the scalar simulation's, to the bit.

The batch runs the trace of the one ControlStep / Plant implementation compiled (flexrt/sim/compiled.py); these
tests hold it to :func:`simulate`, the scalar loop that the bus lockstep tests hold to the bench, sample for sample.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexrt.config import RunConfig
from flexrt.model.build import nominal_params
from flexrt.sim.closed_loop import simulate, simulate_batch
from flexrt.sim.compiled import build
from flexrt.sim.metrics import trace_metrics
from flexrt.sim.stability import check_controller, closed_loop_matrices, closed_loop_matrix
from flexrt.sim.tracing import TraceTooLong
from flexrt.sim.trial import corner_factors, run_trial, true_factors


def _short(cfg: RunConfig, duration: float, **changes: object) -> RunConfig:
    return dataclasses.replace(cfg, duration=duration, metrics=dataclasses.replace(cfg.metrics, window=(0.0, duration)),
                               **changes)


def _with_plant(cfg: RunConfig, factors: np.ndarray) -> RunConfig:
    pert = dict(zip(("I", "J", "K", "MgL"), (float(v) for v in factors), strict=True))
    return dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, perturbation=pert))


def test_corner_factors_are_the_16_sign_combinations() -> None:
    c = corner_factors(0.15)
    assert c.shape == (16, 4)
    assert np.all(np.abs(c) == 0.15)
    assert len({tuple(row) for row in np.sign(c)}) == 16


def test_trial_columns_equal_single_plant_simulations_to_the_bit(default_cfg) -> None:
    cfg = _short(default_cfg, 0.2)
    res = run_trial(cfg, "design_a", spread=0.15)
    assert res.factors.shape == (17, 4) and res.all_stable
    np.testing.assert_array_equal(res.factors[0], true_factors(cfg))
    for i in range(17):
        tr = simulate(_with_plant(cfg, res.factors[i]), "design_a")
        np.testing.assert_array_equal(res.batch.e1[:, i], tr["q1"] - tr["r"], err_msg=f"plant {i}")
        np.testing.assert_array_equal(res.batch.u[:, i], tr["u"], err_msg=f"plant {i}")
    m = trace_metrics(simulate(cfg, "design_a"), cfg.metrics.window)
    assert res.rms_e1[0] == pytest.approx(m["rms_e1"], rel=1e-12)
    assert res.tv[0] == pytest.approx(m["tv_tau"], rel=1e-12)
    assert res.worst_rms_e1 == np.max(res.rms_e1) and res.worst_tv == np.max(res.tv)
    one_thread = run_trial(cfg, "design_a", threads=1)  # how the plants are split over threads changes nothing
    np.testing.assert_array_equal(one_thread.batch.u, res.batch.u)


def test_the_enable_ramp_branch_on_k_is_compiled_to_the_bit(default_cfg) -> None:
    """torque_ramp > 0: the control step branches on the sample index; the batch takes both branches."""
    cfg = _short(default_cfg, 0.2, drive=dataclasses.replace(default_cfg.drive, torque_ramp=0.05))
    kernel = build(cfg, "design_a", 200)
    ramp_end = int(0.05 * cfg.rate_hz)
    assert len(kernel.traces) == 2 and set(kernel.vidx[1:ramp_end]) == {0} and set(kernel.vidx[ramp_end + 1:]) == {1}
    b = simulate_batch(cfg, "design_a", true_factors(cfg).reshape(1, 4))
    tr = simulate(cfg, "design_a")
    np.testing.assert_array_equal(b.u[:, 0], tr["u"])
    np.testing.assert_array_equal(b.e1[:, 0], tr["q1"] - tr["r"])


def test_a_diverging_design_is_flagged_on_every_plant(paper_cfg) -> None:
    plant = dataclasses.replace(paper_cfg.plant, substeps=10)  # paper.yaml's 20 RK4 substeps take the numpy loop
    cfg = _short(paper_cfg, 0.3, plant=plant, controllers={"paper_cfb": paper_cfg.controllers["paper_cfb"]})
    res = run_trial(cfg, "paper_cfb")
    tr = simulate(cfg, "paper_cfb")
    assert tr.diverged and res.diverged[0] and res.diverged_at[0] == tr.diverged_at
    assert not res.all_stable and res.worst_rms_e1 == float("inf")
    assert np.all(np.isnan(res.rms_e1[res.diverged]))
    k = int(round(tr.diverged_at * cfg.rate_hz))  # up to and including that sample, the same torques
    np.testing.assert_array_equal(res.batch.u[: k + 1, 0], tr["u"][: k + 1])
    assert np.all(np.isnan(res.batch.u[k + 1:, 0]))


def test_a_period_too_long_to_compile_runs_the_numpy_loop(default_cfg) -> None:
    """RK4 x 40: the trace passes its line budget; the numpy loop runs the same batch_period, to rounding."""
    cfg = _short(default_cfg, 0.1, plant=dataclasses.replace(default_cfg.plant, substeps=40))
    with pytest.raises(TraceTooLong):
        build(cfg, "design_a", 100)
    b = simulate_batch(cfg, "design_a", true_factors(cfg).reshape(1, 4))
    tr = simulate(cfg, "design_a")
    np.testing.assert_allclose(b.u[:, 0], tr["u"], rtol=0, atol=1e-12)
    assert not b.diverged[0]


def test_the_stability_check_visits_the_trial_corners(default_cfg) -> None:
    worst = check_controller(default_cfg, "design_a")["worst_corner"]
    assert [worst[k] for k in ("I", "J", "K", "MgL")] in corner_factors(0.15).tolist()


def test_the_stability_check_judges_at_the_spread_it_is_given(default_cfg) -> None:
    """The tuner's constraint uses tune.spread, not flexrt check's fixed 15 %: at spread 0 every corner is the
    nominal plant, and a wider spread has a worse worst corner."""
    none = check_controller(default_cfg, "design_a", spread=0.0)
    assert none["closed_loop_radius"]["worst_corner"] == none["closed_loop_radius"]["nominal"]
    assert [none["worst_corner"][k] for k in ("I", "J", "K", "MgL")] == [0.0, 0.0, 0.0, 0.0]
    wide = check_controller(default_cfg, "design_a", spread=0.25)
    worst15 = check_controller(default_cfg, "design_a")["closed_loop_radius"]["worst_corner"]
    assert wide["closed_loop_radius"]["worst_corner"] > worst15
    assert [wide["worst_corner"][k] for k in ("I", "J", "K", "MgL")] in corner_factors(0.25).tolist()


def test_the_compiled_check_matrices_are_the_scalar_ones_to_the_bit(default_cfg) -> None:
    nominal = nominal_params(default_cfg)
    trues = [nominal, nominal.perturbed(0.15, -0.15, 0.15, -0.15)]
    compiled = closed_loop_matrices(default_cfg, "design_a", trues)
    for true, M in zip(trues, compiled, strict=True):
        np.testing.assert_array_equal(M, closed_loop_matrix(default_cfg, "design_a", true))
    fast = check_controller(default_cfg, "design_a", compiled=True)
    assert fast == check_controller(default_cfg, "design_a")


def test_the_two_encoder_design_compiles_to_the_bit(default_cfg) -> None:
    """Design E (observer.measure: [link, motor]) in the compiled batch: each plant's columns equal the scalar
    simulation's, and the compiled check's Jacobians the scalar ones."""
    cfg = _short(default_cfg, 0.2)
    assert default_cfg.controllers["design_e"].observer.measure == ("link", "motor")
    factors = np.vstack([true_factors(cfg), corner_factors(0.15)[[0, 9]]])
    b = simulate_batch(cfg, "design_e", factors)
    for i, f in enumerate(factors):
        tr = simulate(_with_plant(cfg, f), "design_e")
        np.testing.assert_array_equal(b.e1[:, i], tr["q1"] - tr["r"], err_msg=f"plant {i}")
        np.testing.assert_array_equal(b.u[:, i], tr["u"], err_msg=f"plant {i}")
    nominal = nominal_params(default_cfg)
    trues = [nominal, nominal.perturbed(-0.15, 0.15, 0.15, -0.15)]
    for true, M in zip(trues, closed_loop_matrices(default_cfg, "design_e", trues), strict=True):
        np.testing.assert_array_equal(M, closed_loop_matrix(default_cfg, "design_e", true))
