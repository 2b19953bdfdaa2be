"""The true plant's options (``plant.torque_gain``, ``delay_periods``, ``drive_train``, ``link_mode``,
``encoder_noise``): each means the same in the scalar simulation and the compiled batch, each changes the run, and
the model behind them is physical (a stiff mode is the rigid joint, an undamped one conserves energy, a delay's
pieces and the noise's samples are what they say)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexrt.config import RunConfig
from flexrt.model.delay import DelayLine, history_length, pieces, split
from flexrt.model.noise import EncoderNoise
from flexrt.model.plant import Mode, Plant, PlantParams, joint_frequency
from flexrt.sim.closed_loop import simulate, simulate_batch
from flexrt.sim.compiled import build
from flexrt.sim.tracing import TraceTooLong
from flexrt.sim.trial import corner_factors, true_factors
from tests.support.trueplant import EVERYTHING, SIM_ONLY, SINGLE

DURATION = 0.3  # [s] 300 samples: every option has moved u by then
OPTIONS: dict[str, dict[str, object]] = {
    **SINGLE, **SIM_ONLY,
    # all but the link mode: the combination the compiled trace still holds (8 states pass its line budget)
    "combination": {**EVERYTHING, "delay_periods": 2.3, "link_mode": None},
}
ALL = EVERYTHING


def _cfg(base: RunConfig, factors: np.ndarray | None = None, **plant: object) -> RunConfig:
    if factors is not None:
        plant["perturbation"] = dict(zip(("I", "J", "K", "MgL"), (float(v) for v in factors), strict=True))
    return dataclasses.replace(base, duration=DURATION, plant=dataclasses.replace(base.plant, **plant))


@pytest.fixture(scope="module")
def nominal_run(default_cfg) -> object:
    return simulate(_cfg(default_cfg), "design_a")


@pytest.mark.parametrize("option", list(OPTIONS))
def test_the_compiled_batch_plays_the_option_as_simulate_does_to_the_bit(default_cfg, nominal_run, option) -> None:
    """The configured true plant and a corner, in one compiled batch: each column is simulate()'s on that plant,
    e1 and u bit for bit; and the option is not a no-op (the run differs from the default plant's)."""
    cfg = _cfg(default_cfg, **OPTIONS[option])
    n = int(round(DURATION * cfg.rate_hz))
    build(cfg, "design_a", n)  # compiles: not the numpy loop (it would raise TraceTooLong)
    factors = np.vstack([true_factors(cfg), corner_factors(0.15)[5]])
    b = simulate_batch(cfg, "design_a", factors, threads=1)
    assert not b.diverged.any()
    for i, f in enumerate(factors):
        tr = simulate(_cfg(default_cfg, f, **OPTIONS[option]), "design_a")
        assert tr.n == n and not tr.diverged
        np.testing.assert_array_equal(b.e1[:, i], tr["q1"] - tr["r"], err_msg=f"plant {i}")
        np.testing.assert_array_equal(b.u[:, i], tr["u"], err_msg=f"plant {i}")
    tr = simulate(cfg, "design_a")
    change = float(np.max(np.abs(tr["u"] - nominal_run["u"])))
    assert change > 0.01, f"{option}: u moved by {change:g} N m only"  # the smallest, the link mode's: 0.064 N m
    assert not np.array_equal(tr["y"], nominal_run["y"])


def test_all_options_at_once_run_the_numpy_loop_to_rounding(default_cfg, nominal_run) -> None:
    """Both modes (an 8-state plant): the traced period passes the compile budget, so the batch runs the very same
    batch_period on numpy arrays, which agrees with simulate() to rounding (vectorised sin/tanh)."""
    cfg = _cfg(default_cfg, **ALL)
    with pytest.raises(TraceTooLong):
        build(cfg, "design_a", int(round(DURATION * cfg.rate_hz)))
    b = simulate_batch(cfg, "design_a", true_factors(cfg).reshape(1, 4), threads=1)
    tr = simulate(cfg, "design_a")
    np.testing.assert_allclose(b.u[:, 0], tr["u"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.e1[:, 0], tr["q1"] - tr["r"], rtol=0, atol=1e-12)
    assert np.max(np.abs(tr["u"] - nominal_run["u"])) > 0.1


def test_a_true_delay_equal_to_the_designed_one_is_the_default_run(default_cfg, nominal_run) -> None:
    """plant.delay_periods = sensing.delay_periods (1) is no departure: the same bits as null."""
    assert default_cfg.sensing.delay_periods == 1
    tr = simulate(_cfg(default_cfg, delay_periods=1.0), "design_a")
    np.testing.assert_array_equal(tr["u"], nominal_run["u"])


# ------------------------------------------------------------------ the plant's physics


def _mode(ratio: float, zeta: float, fraction: float, inertia: float, p: PlantParams) -> Mode:
    return Mode.of(ratio * joint_frequency(p), zeta, fraction, inertia)


def _open_loop(plant: Plant, periods: int, T: float = 1e-3) -> np.ndarray:
    """(periods + 1, states) under a held sine torque (0.05 N m at 30 rad/s, zero-order hold per period)."""
    x = plant.initial((0.0, 0.0, 0.0, 0.0))
    out = [x]
    for k in range(periods):
        x = plant.advance(x, k * T, 0.05 * math.sin(30.0 * k * T), T)
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("which", ["drive_train", "link_mode"])
def test_a_stiff_mode_tends_to_the_rigid_joint(which: str) -> None:
    """A mode of a far higher frequency than the joint's moves with its inertia: the link and motor angles tend to the
    4-state model's as the mode stiffens, the gap falling about as 1/ratio^2 (the spring's deflection)."""
    p = PlantParams()
    rigid = _open_loop(Plant(p, 1e-5), 150)
    inertia = p.J if which == "drive_train" else p.I
    gaps = []
    for ratio in (5.0, 20.0, 80.0):
        plant = Plant(p, 1e-5, **{which: _mode(ratio, 0.3, 0.4, inertia, p)})
        x = _open_loop(plant, 150)
        gaps.append(float(np.max(np.abs(x[:, [0, 2]] - rigid[:, [0, 2]]))))
    swing = float(np.max(np.abs(rigid[:, 0])))
    assert swing > 1e-3
    assert gaps[0] > 4 * gaps[1] > 16 * gaps[2], gaps  # ~16x per 4x of ratio
    assert gaps[2] < 1e-3 * swing, (gaps, swing)


def _energy(plant: Plant, x: tuple[float, ...]) -> float:
    """Kinetic + spring + gravity energy [J] of a plant with both modes (module docstring of flexrt.model.plant)."""
    p, dt, lm = plant.params, plant.drive_train, plant.link_mode
    assert dt is not None and lm is not None
    q1, w1, q2, w2, qg, wg, qt, wt = x
    i1, i2 = p.I * (1 - lm.fraction), p.I * lm.fraction
    jr, jg = p.J * (1 - dt.fraction), p.J * dt.fraction
    kinetic = 0.5 * (i1 * w1 * w1 + i2 * wt * wt + jr * w2 * w2 + jg * wg * wg)
    springs = 0.5 * (p.K * (q1 - qg) ** 2 + dt.stiffness * (qg - q2) ** 2 + lm.stiffness * (q1 - qt) ** 2)
    return kinetic + springs + p.mgl * (1.0 - math.cos(q1))


def _two_mode_plant(zeta: float, p: PlantParams) -> Plant:
    return Plant(p, 1e-5, drive_train=_mode(3.0, zeta, 0.5, p.J, p), link_mode=_mode(2.5, zeta, 0.3, p.I, p))


@pytest.mark.parametrize("g", [0.0, 9.8])
def test_energy_conserved_with_undamped_modes_without_friction_or_input(g: float) -> None:
    p = PlantParams(a1=0.0, a2=0.0, g=g)
    plant = _two_mode_plant(0.0, p)
    x = (0.3, 0.0, -0.05, 0.0, 0.02, 0.5, 0.25, -1.0)  # every spring preloaded, the modes moving
    e0 = _energy(plant, x)
    for k in range(200):  # 0.2 s: ~8 periods of the joint, ~25 of the drive-train mode
        x = plant.advance(x, k * 1e-3, 0.0, 1e-3)
    assert e0 > 1e-3
    assert abs(_energy(plant, x) - e0) / e0 < 1e-8


def test_damped_modes_only_lose_energy() -> None:
    p = PlantParams(a1=0.0, a2=0.0, g=0.0)
    plant = _two_mode_plant(0.05, p)
    x = (0.0, 0.0, 0.0, 0.0, 0.02, 0.0, 0.01, 0.0)
    energies = [_energy(plant, x)]
    for k in range(100):
        x = plant.advance(x, k * 1e-3, 0.0, 1e-3)
        energies.append(_energy(plant, x))
    assert np.all(np.diff(energies) <= 1e-15) and energies[-1] < 0.9 * energies[0]


def test_torque_gain_scales_the_torque_the_plant_receives() -> None:
    p = PlantParams()
    x = (0.1, 0.2, 0.05, -0.3)
    a = Plant(p, 1e-4, torque_gain=0.7).derivative(x, 0.0, 0.4)
    b = Plant(p, 1e-4).derivative(x, 0.0, 0.7 * 0.4)
    assert a == pytest.approx(b, rel=1e-15, abs=1e-15)


# ------------------------------------------------------------------ delay and noise


def _durations(ps: list[tuple[float, object]]) -> list[float]:
    return [d for d, _ in ps]


@pytest.mark.parametrize(("delay", "n", "f"), [(0.0, 0, 0.0), (1.0, 1, 0.0), (1.5, 1, 0.5), (2.0, 2, 0.0),
                                               (2.3, 2, 0.3), (0.5, 0, 0.5), (2.0000000001, 2, 0.0)])
def test_split_and_history(delay: float, n: int, f: float) -> None:
    got_n, got_f = split(delay)
    assert got_n == n and got_f == pytest.approx(f, abs=1e-12)
    assert history_length(delay) == n + 1


@pytest.mark.parametrize(("delay", "want"), [
    # the command s_k is given at the start of period k (k = 1..6: s = 10, 20, ..); initial history 0.
    # Read d periods late, period k holds s_{k-n-1} for its first f T and s_{k-n} for the rest.
    (0.0, [[10], [20], [30], [40], [50], [60]]),
    (1.0, [[0], [10], [20], [30], [40], [50]]),
    (2.0, [[0], [0], [10], [20], [30], [40]]),
    (0.5, [[0, 10], [10, 20], [20, 30], [30, 40], [40, 50], [50, 60]]),
    (1.5, [[0, 0], [0, 10], [10, 20], [20, 30], [30, 40], [40, 50]]),
    (2.3, [[0, 0], [0, 0], [0, 10], [10, 20], [20, 30], [30, 40]]),
])
def test_the_delay_line_gives_the_hand_computed_pieces(delay: float, want: list[list[int]]) -> None:
    T = 1e-3
    line = DelayLine(delay)
    history = [0.0] * history_length(delay)
    n, f = split(delay)
    for k, values in enumerate(want):
        s = 10.0 * (k + 1)
        got = line.period(s, T)
        by_hand, history = pieces(delay, history, s, T)
        assert got == by_hand  # the line is pieces() with its history threaded
        assert [v for _, v in got] == values, (k, got)
        assert sum(_durations(got)) == pytest.approx(T, rel=1e-12)
        assert _durations(got) == (pytest.approx([T]) if f == 0.0 else pytest.approx([f * T, (1 - f) * T]))


def test_encoder_noise_is_sample_ks_own_and_has_its_std() -> None:
    noise = EncoderNoise(2.0, 5, 1e-3)
    again = EncoderNoise(2.0, 5, 1e-3)
    assert noise.at(17) == again.at(17) == noise(0.017) == noise(17 * 1e-3)
    assert noise.at(17) != noise.at(18) and noise.at(17) != EncoderNoise(2.0, 6, 1e-3).at(17)
    assert [noise.at(k) for k in (3, 1, 2)] == [again.at(k) for k in (3, 1, 2)]  # order of reading changes nothing
    v = np.array([noise.at(k) for k in range(20000)])
    assert v.std(axis=0) == pytest.approx([2.0, 2.0], rel=0.03)
    assert np.abs(v.mean(axis=0)).max() < 4 * 2.0 / math.sqrt(20000)
    assert abs(np.corrcoef(v.T)[0, 1]) < 0.03  # the link and motor encoders' noises are independent
    assert EncoderNoise(0.5, 5, 1e-3).at(17) == pytest.approx(tuple(0.25 * c for c in noise.at(17)), rel=1e-12)
