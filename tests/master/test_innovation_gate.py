"""The innovation gate (supervision.innovation_gate, supervision.innovation_growth): a sample whose link angle is off
the observer's prediction far beyond what the plant can do is not used (at most 2 in a row); the step coasts instead and
the row is flagged implausible (and missed). A frozen encoder on a moving arm stops the run naming it. Lockstep with the
real emulated drive and design A (named: the default config's bench controller is robust_link); the drive's link encoder
is made to glitch once, to keep an offset, or to stick while the arm moves fast."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from flexrt.config import RunConfig, load_config
from flexrt.control.runtime import build_control_step
from flexrt.errors import SafetyStop
from flexrt.master.records import FLAG_IMPLAUSIBLE, FLAG_MISSED
from tests.support.clock import FakeClock
from tests.support.config import ROOT
from tests.support.lockstep import FakeTimer
from tests.support.rig import Rig

GLITCH_AT, GLITCH_COUNTS = 1500, 2000  # SYNC number; ~96 mrad at 2^17 counts/rev
STUCK_AT = 6290  # SYNC number: t ~ 6.28 s, where the sine reference moves at ~2 pi rad/s


def config(gate: float = 0.02) -> RunConfig:
    cfg = load_config(ROOT / "config" / "default.yaml")
    return dataclasses.replace(cfg, hil=dataclasses.replace(cfg.hil, controller="design_a"),
                               supervision=dataclasses.replace(cfg.supervision, max_following_error=None,
                                                               innovation_gate=gate))


def rig_with_encoder(cfg: RunConfig, duration: float, link: Callable[[int, int], int]) -> Rig:
    """A rig whose drive reports ``link(sync number, true link count)`` as its link count."""
    rig = Rig(cfg, duration=duration, step=build_control_step(cfg, cfg.hil_controller()))
    encoders = rig.drive.axis.encoders

    def reported() -> tuple[int, int, int]:
        true_link, motor, velocity = encoders()
        return link(rig.syncs, true_link), motor, velocity

    rig.drive.axis.encoders = reported  # type: ignore[method-assign]
    return rig


def glitch(n: int, counts: int) -> int:
    return counts + GLITCH_COUNTS if n == GLITCH_AT else counts


def run_glitch(gate: float) -> tuple[Rig, np.ndarray]:
    rig = rig_with_encoder(config(gate), 2.0, glitch)
    rig.loop.run(rig.timer)
    rec = rig.loop.records
    return rig, np.abs(np.diff(rec.u[GLITCH_AT - 5: GLITCH_AT + 40]))


def test_a_glitch_is_not_used_and_makes_no_kick() -> None:
    rig, steps = run_glitch(0.02)
    try:
        row = GLITCH_AT - 1
        assert rig.loop.records.flags[row] & (FLAG_IMPLAUSIBLE | FLAG_MISSED) == FLAG_IMPLAUSIBLE | FLAG_MISSED
        assert rig.loop.implausible == 1 and rig.loop.missed == 1
        assert steps.max() <= 0.011  # the recovery bound after the one coasted sample
    finally:
        rig.close()


def test_without_the_gate_the_glitch_kicks() -> None:
    """The control: the same glitch with the gate wide open is used, and the command jumps."""
    rig, steps = run_glitch(10.0)
    try:
        assert rig.loop.implausible == 0
        assert steps.max() > 0.1
    finally:
        rig.close()


def test_a_stuck_encoder_on_a_moving_arm_stops_the_run_naming_it() -> None:
    """Stuck at ~6 rad/s: the frozen-encoder check stops within supervision.frozen_samples (5) samples, before the
    command reaches the limit."""
    held: dict[str, int] = {}

    def stuck(n: int, counts: int) -> int:
        if n >= STUCK_AT:
            return held.setdefault("counts", counts)
        return counts

    rig = rig_with_encoder(config(), 7.0, stuck)
    try:
        with pytest.raises(SafetyStop, match=r"link encoder frozen at t = 6\.\d+ s: the same count for 5 samples "
                                             r"while the observer has the arm moving at [+-]\d\.\d+ rad/s"):
            rig.loop.run(rig.timer)
        assert rig.stopped_row() - (STUCK_AT - 1) <= 8
        rec = rig.loop.records
        limit = rig.loop.cycle.scaling.max_torque
        assert np.abs(rec.u[STUCK_AT - 1: rig.stopped_row() + 1]).max() < 0.9 * limit  # no cycle at the limit
    finally:
        rig.close()


def test_a_lasting_offset_is_taken_after_two_refusals() -> None:
    """The plant really is elsewhere (here: the encoder offset by 600 counts, 29 mrad, from SYNC 1500 on, as after
    a jump the observer could not follow): two samples refused, then taken, and the run goes on without a stop or
    a cycle at the torque limit."""
    rig = rig_with_encoder(config(), 2.0, lambda n, c: c + 600 if n >= GLITCH_AT else c)
    try:
        assert rig.loop.run(rig.timer).completed
        assert rig.loop.implausible == 2
        rec = rig.loop.records
        assert np.abs(rec.u[: rec.n]).max() < 0.9 * rig.loop.cycle.scaling.max_torque
    finally:
        rig.close()


class LateTimer(FakeTimer):
    """The fake timer, waking ``late`` [s] after the deadlines of the waits in ``at`` (no period lost)."""

    def __init__(self, period: float, clock: FakeClock, late: float, at: set[int]) -> None:
        super().__init__(period, clock)
        self.late, self.at = late, at

    def wait(self) -> int:
        n = super().wait()
        if self.waits in self.at:
            self.clock.now += self.late
        return n


@pytest.mark.parametrize("timestamps", ["none", "sync_send"])
def test_a_sample_latched_off_the_grid_is_not_used_unless_stamped(timestamps: str) -> None:
    """SYNCs sent 0.5 ms after their deadline (supervision.max_sync_lateness 0.2 ms) at 6 rad/s: the drive latches them
    3 mrad off where the observer expects. Without stamps those samples are not used (coasted, flagged), the
    others are; with stamps (the default config's sync_echo falls back to the send stamp on a bus without echo,
    as here) the step refers each to its real instant, and none is refused."""
    base = config()
    cfg = dataclasses.replace(base, sensing=dataclasses.replace(base.sensing, timestamps=timestamps))
    rig = Rig(cfg, duration=7.0, step=build_control_step(cfg, cfg.hil_controller()))
    late = {STUCK_AT + 10 * j for j in range(5)}  # waits ~ SYNC numbers, where the arm moves at ~2 pi rad/s
    rig.timer = LateTimer(cfg.period, rig.clock, 0.0005, late)
    try:
        assert rig.loop.run(rig.timer).completed
        rec = rig.loop.records
        refused = {int(c) + 1 for c in rec.cycle[: rec.n][(rec.flags[: rec.n] & FLAG_IMPLAUSIBLE) != 0]}
        if timestamps == "none":
            assert refused == late  # exactly those (row cycle + 1 = the wait that started it)
            assert rig.loop.cycle.guards.refused_off_grid == len(late)
        else:
            assert not refused and rig.loop.cycle.guards.refused_off_grid == 0
            told = rec.sample_offset_us[: rec.n][np.isin(rec.cycle[: rec.n] + 1, list(late))]
            assert told.size == len(late) and np.all(np.abs(told - 500.0) < 50.0), told  # each told its lateness
    finally:
        rig.close()
