"""The observer's gains after a gap: a gap of n coasted periods and its correction decay the estimate error as n + 1
regular samples do, where the one-period gains amplify it (:func:`flexrt.control.ilodesign.gap_gains`)."""

from __future__ import annotations

import numpy as np
import pytest

from flexrt.config import load_config
from flexrt.control.ilodesign import (
    ALIASED,
    GAP_GAIN_LIMIT,
    IloGains,
    error_gain,
    error_system,
    gain_size,
    gap_gains,
)
from flexrt.control.runtime import build_control_step, observer_gains
from flexrt.model.build import nominal_params
from tests.support.config import ROOT

SHIPPED = [("default.yaml", "design_a"), ("default.yaml", "robust_link"), ("two_encoder.yaml", "design_e"),
           ("two_encoder.yaml", "robust_dual")]
GAPS = 20


def _radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _open_loop(c, T: float, g: IloGains) -> np.ndarray:
    """The error system with no correction: a coasted period (its innovation is zero)."""
    return error_system(c, T, IloGains(np.zeros_like(g.L), g.mu1, np.zeros_like(g.mu2)))


@pytest.mark.parametrize(("config", "controller"), SHIPPED)
def test_a_gap_and_its_correction_decay_as_n_plus_one_samples(config: str, controller: str) -> None:
    cfg = load_config(ROOT / "config" / config)
    params, T = nominal_params(cfg), cfg.period
    c = params.coefficients()
    g = observer_gains(cfg.controllers[controller], params, T)
    after = gap_gains(c, T, g, GAPS)
    assert len(after) == GAPS + 1 and after[0] is g
    F = _open_loop(c, T, g)
    rho = _radius(error_system(c, T, g))
    angles = [abs(np.angle(v)) for v in np.linalg.eigvals(F) if abs(v.imag) > 1e-9]
    nominal_worst, placed = 0.0, 0
    for n in range(1, GAPS + 1):
        Fn = np.linalg.matrix_power(F, n)
        nominal_worst = max(nominal_worst, _radius(error_system(c, T, g) @ Fn))
        if any(abs(np.sin((n + 1) * a)) < ALIASED for a in angles):  # the joint's mode aliased: regular gains
            assert after[n] is g
            continue
        if after[n] is g:  # beside an aliased length, a placement whose gain is a kick (test_no_gap_gain_is_a_kick)
            continue
        placed += 1
        assert _radius(error_system(c, T, after[n]) @ Fn) == pytest.approx(rho ** (n + 1), rel=1e-4, abs=1e-9)
    # at 1 kHz the joint's resonance aliases at one gap length (n = 12), and robust_dual's placements at 10 and 14
    # are more than twice its regular gain
    assert placed >= GAPS - 3
    assert nominal_worst > 1.0  # the one-period gains after a gap: the error grows (why gap gains exist)


def test_the_bus_step_carries_gap_gains_and_restores_the_regular_ones() -> None:
    cfg = load_config(ROOT / "config" / "default.yaml")
    step = build_control_step(cfg, "robust_link")
    obs = step.observer
    assert obs.gaps == cfg.supervision.max_missed
    regular = obs._learn
    step.reset(0.0)
    step(0, 0.0)
    step(1, None)  # a lost sample: coasted
    step(2, None)
    used = []
    real_update = obs.update

    def spy(y, u, offset=0.0):  # the learning map the correction after the gap ran with
        used.append(obs._learn)
        real_update(y, u, offset)

    obs.update = spy
    step(3, 0.0)
    assert used == [obs._corrections[2][0]] and used[0] is not regular
    assert obs._learn is regular  # the next regular sample corrects with the regular gains


def test_raw_gains_not_on_whole_channels_keep_their_gains_after_a_gap() -> None:
    cfg = load_config(ROOT / "config" / "default.yaml")
    params, T = nominal_params(cfg), cfg.period
    g = observer_gains(cfg.controllers["design_a"], params, T)
    mixed = IloGains(g.L, g.mu1 * 0.5, g.mu2)
    assert all(a is mixed for a in gap_gains(params.coefficients(), T, mixed, 3))


@pytest.mark.parametrize(("config", "controller"), SHIPPED)
def test_no_gap_gain_is_a_kick(config: str, controller: str) -> None:
    """Beside an aliased gap length the placement needs gains 10-100 times the regular (design A at n = 24, 26, 50,
    52: a CI bench's 85 mrad innovation after 51 coasted periods moved the angle estimate by 5 rad and the run
    diverged); no gap's gain is larger than GAP_GAIN_LIMIT times the regular one, and the lengths that would be keep
    the regular gains."""
    cfg = load_config(ROOT / "config" / config)
    params, T = nominal_params(cfg), cfg.period
    c = params.coefficients()
    g = observer_gains(cfg.controllers[controller], params, T)
    K0, w = error_gain(c, T, g)
    after = gap_gains(c, T, g, 60)
    sizes = [gain_size(error_gain(c, T, a)[0], w) / gain_size(K0, w) for a in after]
    assert max(sizes) <= GAP_GAIN_LIMIT
    kept = [n for n, a in enumerate(after) if n and a is g]
    assert 50 in kept and 12 in kept  # the sizes of those lengths' placements (above 10 for all four designs)
    assert len(kept) <= len(after) // 4  # a rule for the lengths beside aliasing: most gaps keep gains of their own
