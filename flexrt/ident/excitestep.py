"""The excitation as a control step: what ``flexrt identify`` runs through the master's own loop on the bus.

It has the :class:`~flexrt.master.cycle.law.ControlLaw` interface, so bring-up, timing, watchdogs, the stop sequence
and the flight recorder are the real ones. Timeline of control time t [s]:

* ``[0, settle)``: the hold alone, its target ramped from the first sample's angle to ``identify.operating_point``
  (the config's reference, which :func:`identification_config` sets to that, so the master's following-error
  watchdog watches the same target);
* ``[settle, settle + duration)``: the hold plus the excitation torque (:mod:`flexrt.ident.excitation`);
* then :data:`TAIL` s of hold alone, and the run ends.

The hold is a gentle PD on the link angle plus the nominal model's gravity torque at the operating point: it keeps
the slow rigid-body mode (the arm swings freely on its motor) and the unknown load torque from walking the arm off,
and it is known exactly to the fit (which needs none of it: the fit uses the torque commanded). The **position
guard**: a link angle, now or :data:`GUARD_LOOKAHEAD` ahead at its present rate, within ``guard_margin`` of
``link_limits`` ramps the excitation out over :data:`GUARD_RAMP`
and, :data:`GUARD_HOLD` s later, reports the step as diverged, so that the loop runs its stop sequence (torque 0).
The step never reads ``plant.perturbation`` (the true plant is what is to be found).
"""

from __future__ import annotations

import dataclasses
import math

from flexrt.config import RunConfig, validate
from flexrt.config.sections import ReferenceConfig
from flexrt.ident.excitation import excitation
from flexrt.model.build import drive_scaling, make_reference

TAIL = 0.3  # [s] of hold after the excitation
GUARD_RAMP = 0.02  # [s] the excitation ramped out after the guard trips
GUARD_LOOKAHEAD = 0.05  # [s] the guard trips on the link angle predicted this far ahead at its present rate
GUARD_HOLD = 0.3  # [s] after the trip the step reports divergence: the loop's stop sequence takes the torque to 0
VELOCITY_LOWPASS = 60.0  # [rad/s] on the differenced link angle of the hold's damping term: well below the joint's
# resonance (~200 rad/s), whose non-collocated damping would otherwise be negative (measured: unstable at 300)


def controller_view(cfg: RunConfig) -> RunConfig:
    """``cfg`` without the true plant's perturbation: all the controller side of identification may know (the
    emulated drive alone reads ``plant.perturbation``, its secret)."""
    return dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, perturbation={}))


def excitation_factory(cfg: RunConfig, name: str) -> ExcitationStep:
    """The :data:`~flexrt.master.cycle.law.StepFactory` of ``flexrt run --excite``: the step sees the nominal model
    only."""
    return ExcitationStep(controller_view(cfg), name)


def run_duration(cfg: RunConfig) -> float:
    """Seconds of control for an identification run of ``cfg``."""
    i = cfg.identify
    return i.settle + i.duration + TAIL


def identification_config(cfg: RunConfig) -> RunConfig:
    """``cfg`` as an identification run needs it: both encoders (``drive.pdo_layout: compact_dual``, the sample in
    two TPDOs: ``standard`` takes three, and on a slow host its last one misses the collect deadline), the reference
    held at the operating point (the hold's target, watched by the master), the master's position limits set to
    ``identify.link_limits`` where none are configured (a stop behind the step's own guard), the run's length."""
    i = cfg.identify
    ref = ReferenceConfig(kind="smooth_step", start=i.operating_point, end=i.operating_point, t0=0.0,
                          rise_time=1.0, ramp_in=max(i.settle, 0.05))
    hil = dataclasses.replace(cfg.hil, duration=run_duration(cfg))
    supervision = dataclasses.replace(cfg.supervision, position_limits=cfg.supervision.position_limits or i.link_limits)
    return validate(dataclasses.replace(cfg, reference=ref, hil=hil, supervision=supervision,
                                        drive=dataclasses.replace(cfg.drive, pdo_layout="compact_dual")))


class ExcitationStep:
    """Hold + excitation torque from the link angle; see the module docstring. ``tripped_at``: control time [s] the
    position guard tripped (None: it did not)."""

    uses_motor = False  # the link angle only: the fit reads the motor encoder from the records
    sample_offset = 0.0  # [s] set by the loop (sensing.timestamps); the hold does not use it

    def __init__(self, cfg: RunConfig, name: str = "identify") -> None:
        i = cfg.identify
        self.cfg = cfg
        self.T = cfg.period
        self.kp, self.kd = i.hold_stiffness, i.hold_damping
        p = cfg.plant
        self.gravity = p.M * p.g * p.L * math.sin(i.operating_point)  # nominal model only
        self.start = round(i.settle / self.T)
        self.signal = excitation(i.excitation, i.amplitude, i.band, i.duration, cfg.rate_hz, i.seed)
        self.low = i.link_limits[0] + i.guard_margin
        self.high = i.link_limits[1] - i.guard_margin
        self.max_torque = drive_scaling(cfg).max_torque
        self.alpha = 1.0 - math.exp(-VELOCITY_LOWPASS * self.T)
        self.reset()

    def reset(self, y0: float | None = None) -> None:
        self.reference = make_reference(self.cfg, y0)
        self.y_prev: float | None = None
        self.v = 0.0
        self.xhat = (0.0 if y0 is None else y0, 0.0, 0.0 if y0 is None else y0, 0.0)
        self.dhat = 0.0
        self.tripped_at: float | None = None
        self._diverged = False

    def coast(self, k: int) -> None:
        pass

    def diverged(self) -> bool:
        return self._diverged

    def predicted_link(self) -> float:
        return math.nan  # no observer: samples are not gated

    def reference_at(self, k: int) -> tuple[float, ...]:
        """The hold's reference at sample k (what the master's following-error watchdog measures against)."""
        return self.reference(k * self.T)

    def gain(self, k: int) -> float:
        """The excitation's weight at sample k: 1, ramped to 0 over GUARD_RAMP once the guard has tripped."""
        if self.tripped_at is None:
            return 1.0
        return max(0.0, 1.0 - (k * self.T - self.tripped_at) / GUARD_RAMP)

    def __call__(self, k: int, y: float | None, motor: float | None = None) -> float:
        t = k * self.T
        if y is None:  # a missed sample: the angle predicted by the last rate
            y = (self.xhat[0] + self.v * self.T) if self.y_prev is not None else self.xhat[0]
        raw = 0.0 if self.y_prev is None else (y - self.y_prev) / self.T
        self.v += self.alpha * (raw - self.v)
        self.y_prev = y
        # the measured rate, not the hold's low-passed one: the master's frozen-encoder watchdog reads xhat[1] as
        # "the arm is moving", and a lagging rate while the link turns round looks like a frozen count
        self.xhat = (y, raw, y, raw)
        ahead = y + GUARD_LOOKAHEAD * self.v
        if self.tripped_at is None and not (self.low <= y <= self.high and self.low <= ahead <= self.high):
            self.tripped_at = t
        if self.tripped_at is not None and t - self.tripped_at >= GUARD_HOLD:
            self._diverged = True
        r, dr = self.reference(t)[:2]
        u = self.gravity + self.kp * (r - y) + self.kd * (dr - self.v)
        j = k - self.start
        if 0 <= j < self.signal.size:
            u += self.gain(k) * float(self.signal[j])
        return max(-self.max_torque, min(self.max_torque, u))
