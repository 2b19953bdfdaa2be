"""Recovery after a gap (supervision.recovery_step / recovery_samples): while the step coasts and for a while after the
first new measurement the command moves at most recovery_step per sample, so the observer's first corrections
make no torque kick; without gaps nothing changes. Lockstep with the real emulated drive, design A, a run of the
default config whose drive does not answer 12 SYNCs in a row (a 12 ms stall)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexrt.config import RunConfig, load_config
from flexrt.control.runtime import build_control_step
from tests.support.config import ROOT
from tests.support.rig import Rig, run_with_losses

GAP_AT, GAP = 1500, 12


def config(recovery_step: float) -> RunConfig:
    cfg = load_config(ROOT / "config" / "default.yaml")
    return dataclasses.replace(cfg, hil=dataclasses.replace(cfg.hil, controller="design_a"),
                               supervision=dataclasses.replace(cfg.supervision, max_missed=1000,
                                                               max_following_error=None, recovery_step=recovery_step))


def torque(recovery_step: float, gap: int) -> tuple[np.ndarray, np.ndarray]:
    cfg = config(recovery_step)
    run = run_with_losses(cfg, build_control_step(cfg, cfg.hil_controller()), 2.0, range(GAP_AT, GAP_AT + gap))
    return run.k, run.u


def steps_after_gap(k: np.ndarray, u: np.ndarray) -> np.ndarray:
    i = int(np.flatnonzero(k == GAP_AT - 1)[0])  # the row of the first missed sample (SYNC GAP_AT)
    return np.abs(np.diff(u[i - 1: i + GAP + 60]))


@pytest.fixture(scope="module")
def runs() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {"bounded": torque(0.01, GAP), "unbounded": torque(100.0, GAP), "no-gap": torque(0.01, 0),
            "no-gap-unbounded": torque(100.0, 0)}


def test_without_gaps_the_bound_never_acts(runs) -> None:
    assert np.array_equal(runs["no-gap"][1], runs["no-gap-unbounded"][1])


def test_after_a_12_sample_gap_no_step_exceeds_the_bound(runs) -> None:
    bounded, unbounded = steps_after_gap(*runs["bounded"]), steps_after_gap(*runs["unbounded"])
    lsb = 1e-3  # the drive's torque LSB (1 per-mille of 1 N m): the command is quantised after the bound
    assert bounded.max() <= 0.01 + lsb + 1e-12
    assert unbounded.max() > 2 * 0.01  # the kick the bound removes


def start_up_gap(track_steps: bool) -> Rig:
    """Three SYNCs unanswered inside design A's start-up transient (control sample ~7-9, the law stepping by
    ~0.3 N m a sample; the robust designs' torque low-pass keeps theirs below any bound), with the following-error
    watchdog on (0.5 rad) and gaps of 3 bounded after (``recovery_gap`` 3; the default 8 leaves them alone)."""
    cfg = load_config(ROOT / "config" / "default.yaml")
    cfg = dataclasses.replace(cfg, hil=dataclasses.replace(cfg.hil, controller="design_a"),
                              supervision=dataclasses.replace(cfg.supervision, recovery_gap=3))  # a 3-gap is bounded
    step = build_control_step(cfg, cfg.hil_controller())
    step.recovery.track_steps = track_steps  # type: ignore[attr-defined]
    rig = Rig(cfg, duration=0.5, step=step)
    rig.lost_syncs = {11, 12, 13}
    return rig


def test_a_gap_inside_the_start_up_transient_is_not_throttled() -> None:
    """The bound after a gap is the larger of supervision.recovery_step and the law's own recent steps: the start-up
    transient goes on as it would have, and the run completes."""
    rig = start_up_gap(True)
    try:
        assert rig.loop.run(rig.timer).completed
    finally:
        rig.close()


def test_with_a_fixed_bound_the_same_gap_stops_the_run() -> None:
    """The control: a fixed 10 mN m bound throttles the transient and the arm falls 0.5 rad behind (what stopped
    benches at t ~ 0.1 s)."""
    from flexrt.errors import SafetyStop
    rig = start_up_gap(False)
    try:
        with pytest.raises(SafetyStop, match=r"following error \+0\.5\d\d rad at t = 0\.0\d\d s"):
            rig.loop.run(rig.timer)
    finally:
        rig.close()


def test_a_one_sample_gap_inside_a_recovery_does_not_end_it() -> None:
    """A 12-sample gap, then 3 samples later one more missed sample: the recovery the long gap began goes on with
    its bound (a 1-sample gap alone needs none, but this one must not cancel the longer gap's; on a busy host such
    gap sequences walked the torque to its limit)."""
    cfg = config(0.01)
    run = run_with_losses(cfg, build_control_step(cfg, cfg.hil_controller()), 2.0,
                          {*range(GAP_AT, GAP_AT + GAP), GAP_AT + GAP + 3})
    steps = steps_after_gap(run.k, run.u)
    assert steps.max() <= 0.01 + 1e-3 + 1e-12, steps.max()
