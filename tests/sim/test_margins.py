"""The margins (flexrt/sim/linearloop.py, margins.py, robustness.py): the assembled loop is the stability check's
Jacobian, the margins are where a brute-force simulation turns from decaying to growing, the least-damped mode is
read right, and R1-R5 agree with the margins they summarise."""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
import pytest
import scipy.linalg

from flexrt.config import DisturbanceConfig, RunConfig, load_config
from flexrt.config.margins import MarginsConfig
from flexrt.model.build import mode, nominal_params, true_params
from flexrt.sim.closed_loop import simulate
from flexrt.sim.instability import drive_clamp
from flexrt.sim.linearloop import Controller, linear_controller, linear_loop
from flexrt.sim.margins import delay_margin, gain_margins, modes, radius
from flexrt.sim.robustness import requirements
from flexrt.sim.stability import closed_loop_matrix
from flexrt.sim.trial import corner_factors

NAMES = ("design_a", "design_e", "smc")
GAINS = (1.0, 1.3, 0.5)
DELAYS = (0.0, 1.0, 1.5, 2.0, 2.7)  # true delays [periods]; the design's is 1
Q0 = 1e-4  # [rad] the brute-force runs' initial link angle


@pytest.fixture(scope="module")
def cfg(root) -> RunConfig:
    return load_config(root / "config" / "default.yaml")


@pytest.fixture(scope="module")
def ctrls(cfg) -> dict[str, Controller]:
    return {name: linear_controller(cfg, name) for name in NAMES}


def _with_plant(cfg: RunConfig, **plant) -> RunConfig:
    return dc.replace(cfg, plant=dc.replace(cfg.plant, **plant))


def _nonzero(ev: np.ndarray) -> np.ndarray:
    ev = ev[np.abs(ev) > 1e-6]
    return ev[np.lexsort((ev.imag, ev.real))]


# -- 1. the assembled loop is the stability check's Jacobian ---------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("plant", ["nominal", "P15"])
def test_the_assembled_loop_has_the_stability_checks_eigenvalues(cfg, ctrls, name, plant) -> None:
    """Controller linearised once + plant held exactly = the whole period linearised by central differences, for
    every torque gain and true delay (integer and fractional, shorter and longer than the design's)."""
    true = nominal_params(cfg) if plant == "nominal" else true_params(cfg)
    loop = linear_loop(cfg, name, true, ctrls[name])
    for g in GAINS:
        for d in DELAYS:
            M = loop.matrix(g, d)
            ref = closed_loop_matrix(_with_plant(cfg, torque_gain=g, delay_periods=d), name, true)
            assert radius(M) == pytest.approx(radius(ref), abs=1e-8), (g, d)
            # the whole spectrum, not only its radius (the line's copies of past commands add zeros)
            a, b = _nonzero(np.linalg.eigvals(M)), _nonzero(np.linalg.eigvals(ref))
            assert a.shape == b.shape and np.max(np.abs(a - b)) < 1e-6, (g, d)


# -- 2. the margins against a brute-force simulation -----------------------------------------------------------------

def _brute_force_config(cfg: RunConfig) -> RunConfig:
    """The loop the margins describe, simulated: no friction, reference or disturbance, ideal sensing, the P15 arm
    (config/default.yaml's perturbation), a small initial link angle."""
    return dc.replace(cfg, plant=dc.replace(cfg.plant, a1=0.0, a2=0.0, initial_state=(Q0, 0.0, 0.0, 0.0)),
                      reference=dc.replace(cfg.reference, amplitude=0.0, ramp_in=None),
                      disturbance=DisturbanceConfig(kind="zero", amplitude=0.0),
                      sensing=dc.replace(cfg.sensing, quantise_link=False, quantise_torque=False))


@pytest.mark.parametrize(("name", "upper", "delay"), [("design_a", 1.176, 4.97), ("design_e", 1.09, 1.48)])
def test_the_margins_are_where_a_simulation_turns_from_decaying_to_growing(cfg, ctrls, name, upper, delay) -> None:
    """At 0.97x and 1.03x of each margin (upper and lower gain, delay) ``flexrt sim``'s loop decays on the stable
    side and grows on the other; where it stays off the clamp, its growth rate is the one of the loop matrix's
    radius (ln(late / first) = N ln(radius), N the periods between the two RMS segments) to 0.05."""
    base = _brute_force_config(cfg)
    loop = linear_loop(base, name, true_params(base), ctrls[name])
    lo, hi = gain_margins(loop, 1.0)
    dm = delay_margin(loop, 1.0)
    assert hi == pytest.approx(upper, rel=3e-3)  # the figures, to their 3 digits
    assert dm == pytest.approx(delay, rel=3e-3)
    clamp = drive_clamp(base)
    # (field, margin, which side of 0.97 / 1.03 is stable, duration [s]); a run near its boundary grows or decays
    # by radius^N with |radius - 1| ~ 3e-4, which needs the longer runs to show
    cases = [("torque_gain", hi, 0.97, 3.0), ("torque_gain", lo, 1.03, 8.0), ("delay_periods", dm, 0.97, 8.0)]
    for field, margin, stable_side, duration in cases:
        for factor in (0.97, 1.03):
            value = factor * margin
            tr = simulate(_with_plant(base, **{field: value}), name, duration)
            assert not tr.diverged, (field, factor)
            t, e1, u = tr["t"], tr["q1"] - tr["r"], tr["u"]
            first = float(np.sqrt(np.mean(e1[(t >= 1.0) & (t < 2.0)] ** 2)))
            late = float(np.sqrt(np.mean(e1[t >= duration - 1.0] ** 2)))
            growth = math.log(late / first)
            r = radius(loop.matrix(value, 1.0) if field == "torque_gain" else loop.matrix(1.0, value))
            what = (field, factor, value, first, late, r)
            if factor == stable_side:
                assert r < 1.0 and growth < -1.0 and late < 0.2 * Q0, what
            else:
                assert r > 1.0, what
                assert growth > 1.0 or (late > 100 * Q0 and np.max(np.abs(u)) >= clamp * (1 - 1e-9)), what
            if np.max(np.abs(u)) < 0.5 * clamp:  # linear throughout: the rate is the radius's
                assert growth == pytest.approx((duration - 2.0) * cfg.rate_hz * math.log(r), abs=0.05), what


# -- 3. the least-damped mode ----------------------------------------------------------------------------------------

def test_modes_reads_frequency_and_damping_of_a_known_discrete_system() -> None:
    """A 2x2 continuous oscillator (natural frequency 50 Hz, zeta 0.03) sampled at 1 kHz, beside a faster, better
    damped one and a real pole and a pure delay's zero: frequency is the damped one, |Im s| / 2 pi."""
    T = 1e-3

    def oscillator(f_hz: float, zeta: float) -> np.ndarray:
        wn = 2 * math.pi * f_hz
        return scipy.linalg.expm(np.array([[0.0, 1.0], [-wn * wn, -2 * zeta * wn]]) * T)

    M = scipy.linalg.block_diag(oscillator(120.0, 0.4), oscillator(50.0, 0.03), [[math.exp(-200 * T)]], [[0.0]])
    out = modes(M, T)
    assert len(out) == 3  # one per complex pair and the real pole; the zero has none
    assert out[0].frequency_hz == pytest.approx(50.0 * math.sqrt(1 - 0.03**2), rel=1e-9)
    assert out[0].damping == pytest.approx(0.03, rel=1e-9)
    assert out[1].frequency_hz == pytest.approx(120.0 * math.sqrt(1 - 0.4**2), rel=1e-9)
    assert out[1].damping == pytest.approx(0.4, rel=1e-9)
    assert out[2].frequency_hz == pytest.approx(0.0, abs=1e-9) and out[2].damping == pytest.approx(1.0)
    assert modes(oscillator(50.0, 0.03), T)[0].damping == pytest.approx(0.03, rel=1e-9)
    # Python floats, not numpy scalars: R3's value and met come from them, and check --json prints those
    assert all(type(m.frequency_hz) is float and type(m.damping) is float for m in out)


@pytest.mark.parametrize(("name", "f_hz", "zeta"), [("design_a", 57.9, 0.061), ("design_e", 43.9, 0.005)])
def test_the_least_damped_mode_over_the_15_percent_corners(cfg, ctrls, name, f_hz, zeta) -> None:
    """The issue's measurement: design E's worst +/-15 % corner has a ~44 Hz mode at zeta ~0.005, design A's a
    57.9 Hz one at zeta 0.061."""
    least = min((modes(linear_loop(cfg, name, nominal_params(cfg).perturbed(*c), ctrls[name]).matrix(1.0, 1.0),
                       cfg.period)[0] for c in corner_factors(0.15)), key=lambda m: m.damping)
    assert least.frequency_hz == pytest.approx(f_hz, abs=0.1)
    assert least.damping == pytest.approx(zeta, abs=6e-4)


# -- 5. R1-R5 ---------------------------------------------------------------------------------------------------------

def _plants(cfg: RunConfig, spread: float) -> list:
    nominal = nominal_params(cfg)
    return [nominal, *(nominal.perturbed(*c) for c in corner_factors(spread))]


def test_design_a_misses_r1_to_r5_each_by_what_its_margins_say(cfg, ctrls) -> None:
    m = cfg.margins
    ctrl = ctrls["design_a"]
    req = {r.name: r for r in requirements(cfg, "design_a", ctrl=ctrl)}
    assert list(req) == ["R1", "R2", "R3", "R4", "R5"]
    assert not any(r.met for r in req.values()) and all(type(r.met) is bool for r in req.values())
    loops = [linear_loop(cfg, "design_a", p, ctrl) for p in _plants(cfg, m.spread)]
    # R1: some plant's stable gain range does not hold its required span
    spans = [m.gain_nominal] + [m.gain_corners] * (len(loops) - 1)
    ranges = [gain_margins(loop, 1.0) for loop in loops]
    short = [(lo > s[0] or hi < s[1]) for (lo, hi), s in zip(ranges, spans, strict=True)]
    assert req["R1"].value > 0 and any(short)
    assert ranges[0][1] < 2.0 and req["R1"].where == "nominal, gain 2"  # nominal's upper margin: x1.50, +3.5 dB
    # R2: some plant's delay margin is below 3 periods, and the worst one is where R2 is missed
    dms = [delay_margin(loop, 1.0) for loop in loops]
    assert req["R2"].value > 0 and min(dms) < m.delay_periods
    assert min(dms) > 1.0  # stable as designed
    # R3: min_damping minus the least damping of any plant's mode
    least = min((modes(loop.matrix(1.0, 1.0), cfg.period)[0] for loop in loops), key=lambda q: q.damping)
    assert req["R3"].value == pytest.approx(m.min_damping - least.damping, abs=1e-12)
    assert req["R3"].where.endswith("57.9 Hz zeta 0.061")
    # R4: some +/-30 % corner unstable (6 of 16, flexrt check's "10 of 16")
    wide = [radius(linear_loop(cfg, "design_a", p, ctrl).matrix(1.0, 1.0)) for p in _plants(cfg, m.wide_spread)[1:]]
    assert req["R4"].value == pytest.approx(max(wide) - 1.0, abs=1e-12) and sum(r >= 1.0 for r in wide) == 6
    # R5: some plant unstable with the drive-train mode at 3x the joint's frequency
    train = mode(_with_plant(cfg, drive_train=m.drive_train), "drive_train")
    r5 = [radius(linear_loop(cfg, "design_a", p, ctrl, drive_train=train).matrix(1.0, 1.0))
          for p in _plants(cfg, m.spread)]
    assert req["R5"].value == pytest.approx(max(r5) - 1.0, abs=1e-12) and max(r5) > 1.0


@pytest.mark.parametrize("name", NAMES)
def test_each_requirement_is_met_exactly_when_its_margins_say_so(cfg, ctrls, name) -> None:
    """R1 and R2 against the stable ranges of gain and delay of the 17 plants, for every controller (SMC meets R2,
    R3 and R5 by its linearisation)."""
    m = cfg.margins
    req = {r.name: r for r in requirements(cfg, name, ctrl=ctrls[name])}
    loops = [linear_loop(cfg, name, p, ctrls[name]) for p in _plants(cfg, m.spread)]
    spans = [m.gain_nominal] + [m.gain_corners] * (len(loops) - 1)
    covered = all(lo < s[0] and hi > s[1] for (lo, hi), s in
                  zip((gain_margins(loop, 1.0) for loop in loops), spans, strict=True))
    assert req["R1"].met == covered
    assert req["R2"].met == all(delay_margin(loop, 1.0) >= m.delay_periods for loop in loops)
    least = min(modes(loop.matrix(1.0, 1.0), cfg.period)[0].damping for loop in loops)
    assert req["R3"].met == (least >= m.min_damping)
    if name == "smc":
        assert [r.name for r in req.values() if r.met] == ["R2", "R3", "R5"]


def test_a_requirement_set_to_null_is_dropped(cfg, ctrls, tmp_path, root) -> None:
    ctrl = ctrls["design_a"]
    for field, gone in (("delay_periods", "R2"), ("min_damping", "R3"), ("wide_spread", "R4"),
                        ("drive_train", "R5")):
        names = [r.name for r in requirements(cfg, "design_a", dc.replace(cfg.margins, **{field: None}), ctrl)]
        assert gone not in names and len(names) == 4, field
    off = MarginsConfig(gain_nominal=None, gain_corners=None, delay_periods=None, min_damping=None,
                        wide_spread=None, drive_train=None)
    assert requirements(cfg, "design_a", off, ctrl) == []
    only_nominal = requirements(cfg, "design_a", dc.replace(cfg.margins, gain_corners=None), ctrl)
    assert only_nominal[0].name == "R1" and only_nominal[0].where.startswith("nominal")
    # through the config file: null in `margins:` drops it there too
    (tmp_path / "default.yaml").write_text((root / "config" / "default.yaml").read_text())
    (tmp_path / "v.yaml").write_text("extends: default.yaml\nmargins: {delay_periods: null, drive_train: null}\n")
    loaded = load_config(tmp_path / "v.yaml")
    assert [r.name for r in requirements(loaded, "design_a", ctrl=ctrl)] == ["R1", "R3", "R4"]
