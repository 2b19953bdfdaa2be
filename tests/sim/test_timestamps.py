"""Time-stamped samples offline (issue 11, item 3): the latch jitter the simulation plays, and what the stamps
recover of it. A run is a few seconds of design A (config/default.yaml), compared over t in [1, 4] s."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from flexrt.config import JitterConfig, RunConfig
from flexrt.sim.closed_loop import simulate
from flexrt.sim.metrics import trace_metrics
from flexrt.sim.sampling import sample_offsets

DURATION = 4.0
WINDOW = (1.0, 4.0)
KEYS = ("tv_tau", "rms_err_x2", "rms_err_x4", "rms_err_lumped_d")
U100 = JitterConfig(kind="uniform", low_us=0.0, high_us=100.0, seed=3)


def _sensing(cfg: RunConfig, **kw: Any) -> RunConfig:
    return dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, **kw))


def _metrics(cfg: RunConfig) -> dict[str, float]:
    return trace_metrics(simulate(cfg, "design_a", duration=DURATION), WINDOW)


@pytest.fixture(scope="module")
def clean(default_cfg: RunConfig) -> dict[str, float]:
    return _metrics(default_cfg)


def test_stamps_recover_what_the_jitter_costs(default_cfg: RunConfig, clean: dict[str, float]) -> None:
    """U(0, 100 us) latch jitter multiplies the torque TV and the estimate errors several times over; perfect stamps
    bring them back to within a few % of the jitter-free run (measured: 1.01-1.02x), a stamp error of 10 us std
    only part of the way (measured ~3.5x)."""
    jittered = _metrics(_sensing(default_cfg, latch_jitter=U100, timestamps="none"))
    stamped = _metrics(_sensing(default_cfg, latch_jitter=U100, timestamps="sync_echo"))
    noisy = _metrics(_sensing(default_cfg, latch_jitter=U100, timestamps="sync_echo", stamp_error_us=10.0))
    for key in KEYS:
        assert jittered[key] > 3.0 * clean[key], key
        assert stamped[key] < 1.15 * clean[key], key
        assert stamped[key] < noisy[key] < jittered[key], key
    assert abs(stamped["rms_e1"] / clean["rms_e1"] - 1.0) < 0.05


def test_zero_offsets_are_bit_exact(default_cfg: RunConfig) -> None:
    """Stamps on without any jitter or stamp error tell the step offsets of exactly 0: the very same bits as
    without stamps (the lockstep and bench-equals-sim tests pin the path without them)."""
    a = simulate(_sensing(default_cfg, timestamps="none"), "design_a", duration=0.5)
    b = simulate(_sensing(default_cfg, timestamps="sync_echo"), "design_a", duration=0.5)
    for f in ("y", "u", "xh1", "xh2", "xh3", "xh4", "d_lumped_hat", "t"):
        assert np.array_equal(a[f], b[f]), f


def test_offsets_start_at_the_first_sample_and_follow_the_distribution(default_cfg: RunConfig) -> None:
    true, given = sample_offsets(_sensing(default_cfg, latch_jitter=U100, timestamps="sync_send",
                                          stamp_error_us=5.0), 20000)
    assert true[0] == 0.0 and given[0] == 0.0
    assert np.ptp(true) <= 100e-6
    assert np.std(true) == pytest.approx(100e-6 / np.sqrt(12), rel=0.05)
    assert np.std(given - true) == pytest.approx(5e-6, rel=0.05)  # each stamp's error (the origin's: a constant)
    none_true, none_given = sample_offsets(_sensing(default_cfg, latch_jitter=U100, timestamps="none"), 100)
    assert np.array_equal(none_true, true[:100]) and not none_given.any()  # no stamps: the step is told nothing
