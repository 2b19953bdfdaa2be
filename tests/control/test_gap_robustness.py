"""A starved start, replayed in lockstep: the controller must ride through lost samples and skipped periods.

The pattern is one real 20 s default bench on this VM kind (2026-12-24, the first bench after a CI run, robust_link
on the bench): in its first 180 cycles the controller's wake-ups skipped 31 periods (19 overruns, up to 5 periods)
and 20 samples were missed. That bench stopped as diverged at t = 0.201 s, and so did the same pattern in lockstep
(the real loop, step and emulated drive, an injected clock; the drive does not answer the lost SYNCs, the timer
loses the skipped periods): a property of the design, not of the host. The observer corrected the first sample after
a gap with its one-period gains, and across a gap of n periods that map's spectral radius exceeds 1 (robust_link:
5.3 at n = 3); the gap gains (:func:`flexrt.control.ilodesign.gap_gains`) make it the nominal poles' to the n + 1.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexrt.config import RunConfig, load_config
from flexrt.control.runtime import build_control_step
from tests.support.config import ROOT
from tests.support.rig import bursts, run_with_losses

# timer wait number -> periods lost before it; SYNC numbers the drive never answered (1 = the loop's first)
SKIPPED = {2: 1, 112: 1, 119: 1, 120: 1, 122: 1, 124: 1, 125: 1, 126: 2, 141: 1, 142: 1, 143: 2, 146: 2, 148: 2,
           150: 3, 160: 1, 166: 3, 169: 1, 170: 1, 176: 5}
LOST = {1, 2, 109, 110, 112, 113, 120, 124, 125, 133, 143, 146, 148, 150, 151, 166, 169, 170, 175, 176}


def _starved(config: str, controller: str) -> tuple[bool, str]:
    base = load_config(ROOT / "config" / config)
    cfg: RunConfig = dataclasses.replace(base, hil=dataclasses.replace(base.hil, controller=controller))
    run = run_with_losses(cfg, build_control_step(cfg, controller), 1.0, LOST, SKIPPED)
    if run.completed:
        assert run.missed >= len(LOST) and run.skipped == sum(SKIPPED.values())  # the pattern was played
    return run.completed, run.reason


@pytest.mark.parametrize(("config", "controller"), [("default.yaml", "design_a"), ("default.yaml", "robust_link"),
                                                   ("two_encoder.yaml", "design_e"),
                                                   ("two_encoder.yaml", "robust_dual")])
def test_every_shipped_design_rides_through_a_starved_start(config: str, controller: str) -> None:
    completed, reason = _starved(config, controller)
    assert completed, reason


def _random_loss(config: str, controller: str, share: float, seed: int) -> tuple[bool, str, int]:
    base = load_config(ROOT / "config" / config)
    cfg: RunConfig = dataclasses.replace(base, hil=dataclasses.replace(base.hil, controller=controller))
    rng = np.random.default_rng(seed)
    run = run_with_losses(cfg, build_control_step(cfg, controller), 2.0,
                          {n for n in range(1, 2200) if rng.random() < share})
    return run.completed, run.reason, run.missed


@pytest.mark.parametrize(("share", "seed"), [(0.2, 1), (0.3, 2)])
@pytest.mark.parametrize(("config", "controller"), [("default.yaml", "design_a"), ("default.yaml", "robust_link"),
                                                   ("two_encoder.yaml", "design_e"),
                                                   ("two_encoder.yaml", "robust_dual")])
def test_every_shipped_design_rides_through_random_sample_loss(config: str, controller: str, share: float,
                                                              seed: int) -> None:
    """A drive whose answers miss the deadline at random, 20 or 30 % of them (a bench on a slow host: compact_dual
    at 1 kHz, 2026-12-24, missed 7-72 % and robust_dual left the reference by 0.5 rad within 0.3 s). With the
    torque bound after every gap of 2 or more (``recovery_gap`` 2, before) the bound was on most of the time, a rate
    limit inside the loop: robust_dual stopped on its following error with the second pattern, design E with the
    first. Gaps shorter than 8 now make no kick the bound is for (their largest step after is 4-15 mN m against the
    law's own 4-8: docs/explanation/freshness.md, "Recovery after a gap")."""
    completed, reason, missed = _random_loss(config, controller, share, seed)
    assert completed, reason
    assert missed >= 0.8 * share * 2000  # the pattern was played: most of 2 s of samples lost at that share


@pytest.mark.parametrize("controller", ["design_a", "robust_link"])
def test_a_long_gap_in_the_transient_is_ridden_through(controller: str) -> None:
    """51 SYNCs unanswered in the start-up transient, with ``supervision.max_missed`` 200 (a CI bench's stamp test:
    its first sample after the gap was 85 mrad off the prediction). The gains of the 50-sample gap, used beyond it,
    were 135 times design A's regular gain, and both designs diverged just after the gap; now a gap beyond the
    longest designed, and a length whose placed gain is a kick, take the regular gains, and the run completes."""
    base = load_config(ROOT / "config" / "default.yaml")
    cfg = dataclasses.replace(base, hil=dataclasses.replace(base.hil, controller=controller),
                              supervision=dataclasses.replace(base.supervision, max_missed=200,
                                                              max_following_error=None),
                              emulator=dataclasses.replace(base.emulator, sync_timeout_periods=200))
    run = run_with_losses(cfg, build_control_step(cfg, controller), 0.4, range(40, 91))
    assert run.completed, run.reason
    assert run.missed >= 51


@pytest.mark.parametrize("seed", [0, 3])
def test_design_a_rides_through_bursts_of_lost_samples(seed: int) -> None:
    """Design A, as the bench stamp test runs it (``supervision.max_missed`` 200, no following-error stop), with
    about 28 % of 2 s of samples lost in bursts of 8 on average (up to ~40): the run completes (measured: 8 seeds
    of 8; 3 of 8 at 40 % in bursts of 20, none at 60 % in bursts of 10)."""
    base = load_config(ROOT / "config" / "default.yaml")
    cfg = dataclasses.replace(base, hil=dataclasses.replace(base.hil, controller="design_a"),
                              supervision=dataclasses.replace(base.supervision, max_missed=200,
                                                              max_following_error=None),
                              emulator=dataclasses.replace(base.emulator, sync_timeout_periods=200))
    lost = bursts(0.28, 8.0, seed)
    run = run_with_losses(cfg, build_control_step(cfg, "design_a"), 2.0, lost)
    assert run.completed, run.reason
    assert run.missed >= 0.9 * len([n for n in lost if n <= 2000])
