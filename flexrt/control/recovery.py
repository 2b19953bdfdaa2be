"""Recovery after a gap: the torque bound that follows samples the step had to coast over.

While the step coasts (no sample used: none arrived by the deadline, the gate refused it, or the loop skipped the
period) and for ``supervision.recovery_samples`` after the next measurement, each command may move at most the
gap's bound from the last one: the larger of ``supervision.recovery_step`` and the law's own largest recent step,
so that the observer's first corrections make no torque kick and a start-up transient is not throttled by a gap
inside it. A gap shorter than ``supervision.recovery_gap`` whose next sample is within
``supervision.innovation_gate`` of the prediction is not bounded after (the observer's gap gains make its first
correction no kick). The recovery counts down on the samples the bound did not bite, and lasts at most twice
``recovery_samples``. docs/explanation/freshness.md, "Recovery after a gap".

:class:`GapRecovery` holds that state for one :class:`~flexrt.control.runtime.ControlStep`. It keeps plain Python
numbers, and acts only after a gap, which offline runs never have: the traced and compiled batch
(:mod:`flexrt.sim.compiled`) passes through it without a branch on a traced value.
"""

from __future__ import annotations

from typing import Any

from flexrt.config.operation import SupervisionConfig
from flexrt.ops import Ops

STEP_PEAK_DECAY = 0.98  # per sample: the bound after a gap remembers the law's steps of the last ~50 samples


class GapRecovery:
    """The bound after gaps of one step. Per period the step calls :meth:`coasted` (no sample used) or, on the first
    measurement after a gap, :meth:`resumed`; then :meth:`bound` on the command it sends and :meth:`commanded` once
    it is sent. ``track_steps``: remember the law's recent steps (scalar runs; a traced run has no gaps)."""

    def __init__(self, supervision: SupervisionConfig, track_steps: bool):
        self.step = supervision.recovery_step  # [N m per sample] the least bound after a gap
        self.samples = supervision.recovery_samples
        self.short = supervision.recovery_gap  # gaps shorter than this [samples] are not bounded after ...
        self.jump = supervision.innovation_gate  # [rad] ... unless their next sample is this far off the prediction
        self.track_steps = track_steps
        self.reset()

    def reset(self) -> None:
        self.coasting = False  # a sample or a period was missed since the last measurement
        self.recovering = 0  # samples left with the torque rate bounded
        self.budget = 0  # samples the bound may still last
        self.gap = 0  # samples coasted in the last gap
        self.step_peak = 0.0  # [N m] the largest recent step of the command (decaying by STEP_PEAK_DECAY a sample)
        self.gap_step = self.step  # [N m] the bound of the present gap
        self.gap_in_recovery = False  # the present gap began while a recovery was under way
        self.after_gap = False  # this measurement is the first after a gap (its step is no measure of the law's)

    def coasted(self) -> None:
        """A period with no sample used. The gap's bound is fixed when it begins; a gap inside a recovery keeps that
        recovery's bound."""
        if not self.coasting:
            self.gap = 0
            self.gap_in_recovery = self.recovering > 0
            if not self.gap_in_recovery:
                self.gap_step = max(self.step, self.step_peak)
        self.coasting = True
        self.gap += 1
        self.recovering = self.samples
        self.budget = 2 * self.samples

    def resumed(self, y: Any, predicted: Any) -> int:
        """The first measurement ``y`` [rad] after a gap, with the link angle the observer ``predicted`` for it:
        returns the gap's length [samples coasted], whose gains the observer's correction takes. The bound goes on,
        unless the gap was short, began outside a recovery and the sample is near the prediction."""
        self.coasting = False
        self.after_gap = True
        if self.gap < self.short and not self.gap_in_recovery and abs(y - predicted) <= self.jump:
            self.recovering = 0
        return self.gap

    def bound(self, u: Any, u_prev: Any, ops: Ops) -> Any:
        """The command ``u`` [N m] to send after ``u_prev``: within the gap's bound of it while recovering."""
        if not self.recovering:
            return u
        bounded = ops.clip(u, u_prev - self.gap_step, u_prev + self.gap_step)
        if not self.coasting:  # counts down on samples the bound did not bite, at most 2x as long
            self.budget -= 1
            if bounded == u or self.budget <= 0:
                self.recovering -= 1
        return bounded

    def commanded(self, u: Any, u_prev: Any) -> None:
        """Command ``u`` [N m] was sent after ``u_prev``. The law's recent largest step decays and takes
        undisturbed steps only: not a correction after a gap nor a bounded recovery (a kick counted here widened the
        next gap's bound, and a few short gaps walked the torque to its limit on a busy host)."""
        if self.track_steps and not self.coasting:
            undisturbed = not (self.recovering or self.after_gap)
            self.step_peak = max(abs(u - u_prev) if undisturbed else 0.0, STEP_PEAK_DECAY * self.step_peak)
        self.after_gap = False
