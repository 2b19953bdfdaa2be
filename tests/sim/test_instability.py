"""The ``unstable`` verdict (flexrt/sim/instability.py): each clause on synthetic signals, the bounded limit cycles
of designs A and E on a plant seen with a 1.3x torque gain, and no run that is stable today flagged."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexrt.config import RunConfig, load_config
from flexrt.model.build import true_params
from flexrt.sim import instability as ins
from flexrt.sim.closed_loop import simulate
from flexrt.sim.instability import drive_clamp, judge
from flexrt.sim.metrics import trace_metrics
from flexrt.sim.montecarlo import run_monte_carlo
from flexrt.sim.runfolder import comparison_table
from flexrt.sim.stability import closed_loop_matrix
from flexrt.sim.trial import run_trial
from flexrt.tune.objective import evaluate

T = np.arange(10000) * 1e-3  # 10 s at 1 kHz
WINDOW = (2.0, 10.0)
SLOW = 0.005 * np.sin(T)  # a stable run's slow tracking error (the 1 rad/s reference's), 5 mrad amplitude
P15 = np.array([0.15, -0.15, -0.15, 0.15])


def _verdict(e1: np.ndarray, u: np.ndarray | None = None) -> ins.Instability:
    return judge(e1, np.zeros_like(e1) if u is None else u, T, WINDOW, 1.0)


def test_a_decaying_oscillation_is_not_flagged_a_sustained_one_is() -> None:
    decaying = _verdict(SLOW + 0.05 * np.exp(-T / 1.5) * np.sin(2 * np.pi * 20 * T))
    assert not decaying.unstable[0] and decaying.reason(0) is None
    first, last = (0.05 / math.sqrt(2) * math.sqrt(np.mean(np.exp(-2 * T[(T >= a) & (T < a + 2)] / 1.5)))
                   for a in (2.0, 8.0))
    assert decaying.osc_last[0] == pytest.approx(last, rel=0.03)  # 0.10 mrad, of 21 mrad at the start
    assert decaying.osc_ratio[0] == pytest.approx(last / first, rel=0.08)  # 0.018 (its segments lose 0.05 s)
    sustained = _verdict(SLOW + 0.03 * np.sin(2 * np.pi * 20 * T))
    assert sustained.unstable[0] and not sustained.diverged[0]
    assert sustained.osc_last[0] == pytest.approx(0.03 / math.sqrt(2), rel=0.01)  # the 20 Hz part whole
    assert sustained.osc_ratio[0] == pytest.approx(1.0, abs=0.01)
    assert sustained.reason(0) == "sustained oscillation 21.0 mrad RMS"
    slowly = _verdict(SLOW + 0.03 * np.exp(-T / 10) * np.sin(2 * np.pi * 20 * T))  # decays 0.55x over the window
    assert slowly.osc_ratio[0] == pytest.approx(np.exp(-0.6), rel=0.02) and not slowly.unstable[0]
    below = _verdict(SLOW + 0.014 * np.sin(2 * np.pi * 20 * T))  # 9.9 mrad RMS: under the 11 mrad floor
    assert below.osc_last[0] == pytest.approx(0.0099, rel=0.01) and not below.unstable[0]


def test_the_slow_tracking_error_is_not_an_oscillation() -> None:
    v = _verdict(40 * SLOW)  # 0.2 rad amplitude at 1 rad/s: the moving mean removes it
    assert v.osc_last[0] < 1e-4 and not v.unstable[0]


def test_torque_at_the_clamp_counts_beyond_its_share() -> None:
    e1 = SLOW.copy()
    window = np.flatnonzero(T >= WINDOW[0])
    u = np.full(T.size, 0.5)
    u[window[::20]] = 1.0  # 5 % of the window's samples at +clamp, ...
    u[window[7::50]] = -1.0  # ... 2 % at -clamp
    u[window[5::40]] = 1.0 - 1e-4  # a tenth of an LSB below: not at the clamp
    u[: window[0]] = 1.0  # before the window: not judged
    v = _verdict(e1, u)
    assert v.clamp_share[0] == pytest.approx(0.07, abs=2e-4) and v.unstable[0]
    assert v.reason(0) == "torque at the clamp 7 %"
    u[window[7::50]] = 0.5
    u[window[::20]] = 0.5
    u[window[::25]] = 1.0  # 4 %: under the 4.5 % share
    v = _verdict(e1, u)
    assert v.clamp_share[0] == pytest.approx(0.04, abs=2e-4) and not v.unstable[0]


def test_a_growing_oscillation_is_flagged_above_its_floor() -> None:
    growing = SLOW + 0.0005 * np.exp(T / 4) * np.sin(2 * np.pi * 20 * T)  # x e^1.5 = 4.5 first to last segment
    v = _verdict(growing)
    assert v.osc_ratio[0] == pytest.approx(np.exp(1.5), rel=0.1) and v.osc_last[0] == pytest.approx(3.4e-3, rel=0.05)
    assert v.osc_last[0] < ins.OSC_FLOOR and v.clamp_share[0] == 0.0  # neither of the other clauses
    assert v.unstable[0] and v.reason(0).startswith("oscillation growing x4.")
    small = _verdict(SLOW + 0.1 * (growing - SLOW))  # the same growth to 0.34 mrad RMS: below the 1 mrad floor
    assert small.osc_ratio[0] == pytest.approx(v.osc_ratio[0], rel=1e-3) and not small.unstable[0]


def test_a_short_window_of_slow_tracking_error_is_not_a_growth() -> None:
    """2 s of the 1 rad/s reference's error: its RMS grows 10x from the first to the last half second as the
    phase moves, which a clause on e1 itself took for a growing error (design E in a 3 s run)."""
    t = T[:3000]
    e1 = 0.005 * np.sin(t - 1.2)
    v = judge(e1, np.zeros_like(e1), t, (1.0, 3.0), 1.0)
    first, last = (np.sqrt(np.mean(e1[(t >= a) & (t < a + 0.5)] ** 2)) for a in (1.0, 2.5))
    assert last / first > 5 and not v.unstable[0] and v.osc_last[0] < 1e-5


def test_diverged_or_non_finite_is_unstable_and_the_batch_is_the_single_path() -> None:
    nan = SLOW.copy()
    nan[8000:] = np.nan  # a batch's diverged column is NaN
    cols = [SLOW, SLOW + 0.03 * np.sin(2 * np.pi * 20 * T), 0.0005 * np.exp(T / 4) * np.sin(2 * np.pi * 20 * T), nan]
    e1 = np.stack(cols, axis=1)
    u = np.zeros_like(e1)
    batch = judge(e1, u, T, WINDOW, 1.0, np.array([False, False, False, False]))
    np.testing.assert_array_equal(batch.unstable, [False, True, True, True])
    assert batch.reason(3) == "diverged" and batch.diverged.tolist() == [False, False, False, True]
    for i, col in enumerate(cols[:3]):
        one = _verdict(col)
        assert (one.unstable[0], one.reason(0)) == (batch.unstable[i], batch.reason(i))
        assert one.osc_last[0] == pytest.approx(batch.osc_last[i], rel=1e-12)
        assert one.osc_ratio[0] == pytest.approx(batch.osc_ratio[i], rel=1e-12)
    flagged = judge(SLOW, np.zeros_like(SLOW), T, WINDOW, 1.0, True)  # the run's own flag (a scalar trace)
    assert flagged.unstable[0] and flagged.reason(0) == "diverged"


def test_a_window_past_the_run_judges_its_last_half() -> None:
    e1 = 0.03 * np.sin(2 * np.pi * 20 * T[:1000])  # a 1 s run, the window from 2 s
    v = judge(e1, np.zeros_like(e1), T[:1000], WINDOW, 1.0)
    assert v.unstable[0] and v.osc_last[0] == pytest.approx(0.03 / math.sqrt(2), rel=0.02)


# --- the simulation ---------------------------------------------------------------------------------------------


def _torque_gain(cfg: RunConfig, g: float) -> RunConfig:
    """``cfg`` on the P15 plant seen with a torque gain ``g``: I, J, K and MgL of P15 divided by g."""
    f = (1 + P15) / g - 1
    pert = dict(zip(("I", "J", "K", "MgL"), (float(v) for v in f), strict=True))
    return dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, perturbation=pert))


@pytest.fixture(scope="module")
def gain13(default_cfg) -> RunConfig:
    return _torque_gain(default_cfg, 1.3)


@pytest.mark.parametrize(("name", "radius", "share", "osc"), [("design_e", 1.0157, 0.521, 0.0437),
                                                              ("design_a", 1.0107, 0.943, 0.193)])
def test_a_torque_gain_of_13_is_a_bounded_limit_cycle_flagged_unstable(gain13, name, radius, share, osc) -> None:
    """Designs A and E on P15 with a 1.3x torque gain: the linearised loop at that plant unstable, the run bounded
    (not diverged) with the torque at the clamp much of the time: unstable, by both the clamp and the oscillation
    clause, in flexrt sim's metrics and in the table."""
    rho = np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(gain13, name, true_params(gain13)))))
    assert rho == pytest.approx(radius, abs=2e-4) and rho > 1
    tr = simulate(gain13, name)
    m = trace_metrics(tr, gain13.metrics.window, drive_clamp(gain13))
    assert not m["diverged"] and m["unstable"]
    v = judge(tr["q1"] - tr["r"], tr["u"], tr["t"], gain13.metrics.window, drive_clamp(gain13))
    assert v.clamp_share[0] == pytest.approx(share, abs=0.02) and v.osc_last[0] == pytest.approx(osc, rel=0.1)
    assert v.osc_ratio[0] > 0.9
    assert m["unstable_reason"].startswith("torque at the clamp") and "sustained oscillation" in m["unstable_reason"]
    table = comparison_table({name: m})
    assert f"{name} unstable: torque at the clamp" in table and " unstable " in table.splitlines()[2]


def test_the_trial_and_the_tuner_count_the_limit_cycle_as_failed(gain13) -> None:
    trial = run_trial(gain13, "design_e", threads=1)
    assert not trial.diverged.any() and trial.unstable.tolist() == [True] + [False] * 16  # the corners are fine
    assert not trial.all_stable and trial.worst_rms_e1 == math.inf and trial.worst_tv == math.inf
    assert trial.rms_e1[0] == pytest.approx(0.0497, rel=0.05)  # bounded: today's figure, which looked fine
    # the tuner without its margins (design E misses R1-R5, which would keep it from being simulated at all)
    off = dataclasses.replace(gain13.margins, gain_nominal=None, gain_corners=None, delay_periods=None,
                              min_damping=None, wide_spread=None, drive_train=None)
    ev = evaluate(dataclasses.replace(gain13, margins=off), "design_e", 0.15, 0.999)  # the linearised check passes
    assert ev.radius_worst < 0.999 and ev.diverged == 1 and not ev.feasible
    assert ev.rms_e1 == math.inf and ev.tv == math.inf and math.isfinite(ev.worst_corner_rms_e1)


def test_the_monte_carlo_counts_unstable_plants_apart(default_cfg) -> None:
    """Design A over +/-45 %: some plants land in the limit cycle; stable means neither diverged nor unstable."""
    cfg = dataclasses.replace(default_cfg, duration=4.0, controllers={"design_a": default_cfg.controllers["design_a"]},
                              metrics=dataclasses.replace(default_cfg.metrics, window=(2.0, 4.0)))
    summary, rms, factors = run_monte_carlo(cfg, 24, 0.45, seed=3, show_progress=False, workers=1)
    s = summary["controllers"]["design_a"]
    # plants 0, 2 and 22: the three whose linearised loop has a radius above 1 (1.030, 1.007, 1.005)
    assert s["diverged"] == 0 and s["unstable"] == 3
    assert s["fraction_stable"] == pytest.approx(1 - 3 / 24)
    assert s["rms_e1"]["max"] < 0.01 < float(np.max(rms["design_a"]))  # the percentiles over the stable plants


# --- nothing stable today is flagged ----------------------------------------------------------------------------


def test_the_shipped_default_runs_are_not_flagged(default_metrics) -> None:
    for name, m in default_metrics.items():
        assert not m["diverged"] and m["unstable"] is False and m["unstable_reason"] is None, name


@pytest.mark.parametrize("config", ["default.yaml", "two_encoder_500hz.yaml", "two_encoder_2khz.yaml"])
def test_no_trial_plant_of_the_shipped_designs_is_flagged(root, config) -> None:
    """P15 and the 16 corners of every controller, and the single run flexrt sim makes: none flagged, with the
    largest figures (the 500 Hz sliding mode's, its sign switching) well inside the thresholds."""
    cfg = load_config(root / "config" / config)
    worst = {"clamp_share": 0.0, "osc_last": 0.0}
    for name in cfg.controllers:
        trial = run_trial(cfg, name, threads=1)
        assert not trial.unstable.any() and trial.all_stable, (name, [trial.verdict.reason(i) for i in range(17)])
        for k in worst:
            worst[k] = max(worst[k], float(np.max(getattr(trial.verdict, k))))
        if config != "default.yaml":  # default.yaml's single runs: the fixture above
            m = trace_metrics(simulate(cfg, name), cfg.metrics.window, drive_clamp(cfg))
            assert m["unstable"] is False, (name, m["unstable_reason"])
    assert worst["clamp_share"] < ins.CLAMP_SHARE / 1.5 and worst["osc_last"] < ins.OSC_FLOOR / 2
    if config == "two_encoder_500hz.yaml":
        assert worst["clamp_share"] == pytest.approx(0.027, abs=0.003)
        assert worst["osc_last"] == pytest.approx(0.0052, rel=0.1)
