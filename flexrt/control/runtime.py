"""One control step: observer + control law + output shaping, the same object offline and on the bus.

Per sample k (taken at t_k = k T) the step receives the link angle y_k and returns the torque command. With a
one-period transport delay (a CANopen drive applies it at SYNC k+1) a delay-aware observer is fed the torque
acting over [t_k, t_{k+1}), the command of the previous sample; the one-step predictor runs the law on the
observer's prediction for t_{k+1}, when the new torque starts to act.

Contract: the torque a step returns is the torque the drive applies (low-passed, clamped to 0x6072, scaled by the
enable ramp ``drive.torque_ramp`` and, with ``quantise``, rounded to the drive's LSB), and the observer is fed
exactly that torque over the period it acts in: never the unshaped law output. The step does no I/O and reads no
clock; t_k = k T comes from the caller, and so does a time-stamped sample's offset from it (``sample_offset``).

First enable (``reset(y0)``, docs/design.md "First enable"): control starts where the arm is. The observer starts
from rest at the measured link angle y0 (:func:`rest_state`) and the law tracks the reference shifted to start at
y0 (:func:`~flexrt.model.build.make_reference`), the same offline (:func:`flexrt.sim.closed_loop.simulate`) and on
the bus (:class:`flexrt.master.cycle.phases.ControlCycle`), so that the two stay equal bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

from flexrt.config import ControllerConfig, RunConfig
from flexrt.control.divergence import beyond_bounds
from flexrt.control.ilodesign import IloGains, design_ilo, design_ilo2, design_poles, gap_gains
from flexrt.control.laws import CommandFilteredBackstepping, SlidingModeBackstepping
from flexrt.control.observer import Ilo
from flexrt.control.recovery import GapRecovery
from flexrt.errors import ConfigError
from flexrt.model.build import Reference, drive_scaling, make_reference, max_disturbance, nominal_params
from flexrt.model.plant import PlantParams
from flexrt.model.scaling import Scaling
from flexrt.ops import SCALAR, Ops

GAP_GAINS_MAX = 50  # [periods] gaps with gains of their own: each costs a placement at start (~30 ms)

def observer_gains(cc: ControllerConfig, params: PlantParams, T: float) -> IloGains:
    """Raw gains from the config, or the pole-placement design for this sample period."""
    o = cc.observer
    if o.gains is not None:
        return IloGains.of(o.gains.L, o.gains.mu1, o.gains.mu2)
    d = o.design
    assert d is not None
    if "motor" in o.measure:  # two encoders: 6 poles, learning on the link side and the matched channel
        return design_ilo2(params.coefficients(), T, design_poles(d.pattern, d.radius, d.poles, 6))
    return design_ilo(params.coefficients(), T, design_poles(d.pattern, d.radius, d.poles), d.channel)


def rest_state(params: PlantParams, y0: float) -> tuple[float, float, float, float]:
    """The arm at rest with its link at ``y0`` [rad]: rates zero, the spring holding the link against gravity
    (I q1'' = 0: K (q2 - q1) = M g L sin q1), so q2 = y0 + M g L sin(y0) / K [rad]."""
    return (y0, 0.0, y0 + params.mgl * math.sin(y0) / params.K, 0.0)


def smc_eta(cc: ControllerConfig, cfg: RunConfig) -> float:
    return cc.eta if cc.eta is not None else 1.2 * max_disturbance(cfg) + 0.05


class ControlStep:
    """Observer + law + torque shaping. Call ``step(k, y)`` once per sample k = 0, 1, ... (or ``coast(k)`` for a
    period without SYNC); returns the torque [N m].

    The returned torque is clamped to the drive's max torque (0x6072), scaled by min(1, t_k / drive.torque_ramp)
    (when the ramp is on) and, when ``quantise`` is set, rounded to the drive's LSB, so that the observer is fed
    exactly the torque the drive applies.
    After a call: ``xhat`` is the estimate of x(t_k) from before this sample's update, ``u_law`` the unshaped
    law output [N m], ``dhat`` the lumped disturbance estimate d2 + (I/J) d1 [rad/s^2]. ``params`` is the
    nominal model (``nominal_params`` of the config unless given).
    """

    def __init__(self, cfg: RunConfig, name: str, quantise: bool, ops: Ops = SCALAR,
                 params: PlantParams | None = None, gaps: int = 0):
        cc = cfg.controllers[name]
        self.name = name
        self.cfg = cc
        self.run_cfg = cfg
        self.ops = ops
        self.T = T = cfg.period
        self.params = params or nominal_params(cfg)
        self.reference: Reference = make_reference(cfg)
        self.scaling: Scaling = drive_scaling(cfg)
        self.quantise = quantise
        self.delay = cfg.sensing.delay_periods
        gains = observer_gains(cc, self.params, T)
        after_gap = gap_gains(self.params.coefficients(), T, gains, gaps) if gaps else ()
        self.observer = Ilo(self.params, T, gains, cc.observer.friction_in_model, ops, after_gap)
        self.uses_motor = self.observer.two  # observer.measure: [link, motor]: the step needs the motor angle too
        self.delay_aware = cc.observer.delay_aware
        self.predictor = cc.predictor
        if self.predictor and not (self.delay == 1 and self.delay_aware):
            raise ConfigError(f"controllers.{name}.predictor: needs sensing.delay_periods 1 and a delay-aware observer")
        if cc.kind == "smc_backstepping":
            self.law: Any = SlidingModeBackstepping(self.params, cc.k, smc_eta(cc, cfg), cc.boundary_layer, ops)
        else:
            delta = cc.kind == "cfb_delta"
            coupling = cc.kappa if delta else self.params.coefficients().a23
            self.law = CommandFilteredBackstepping(self.params, T, cc.k, cc.filter.wn, cc.filter.zeta, delta,
                                                   coupling, cc.filter.initialise, ops)
        self.lowpass_a = math.exp(-cc.torque_lowpass * T) if cc.torque_lowpass else 0.0
        self.u_max = self.scaling.max_torque
        self.ramp_rate = T / cfg.drive.torque_ramp if cfg.drive.torque_ramp > 0 else 0.0  # scale per sample
        self.track_steps = ops is SCALAR  # scalar runs: each sample's reference evaluated once (traced: every call)
        self.recovery = GapRecovery(cfg.supervision, self.track_steps)  # the torque bound after a gap
        self.x0 = tuple(cfg.plant.initial_state)
        self.divergence = cfg.divergence
        # [s] the next sample's real instant minus k T (time-stamped samples, docs/design.md): set by the caller
        # before the call; 0: on the grid, the step bit for bit as without stamps
        self.sample_offset = 0.0
        self.reset()

    def reset(self, y0: float | None = None) -> None:
        """Back to the initial state, for a control start at sample k = 0 with the link measured at ``y0`` [rad]:
        the observer from :func:`rest_state` there and the reference shifted to start there (``reference.ramp_in``).
        None: the observer from ``plant.initial_state``, the reference as configured."""
        self.reference = make_reference(self.run_cfg, y0)
        self._ref_k = -1  # the sample whose reference _ref is (scalar runs: each sample's evaluated once)
        self._ref: tuple[Any, ...] = ()
        self.observer.reset(self.x0 if y0 is None else rest_state(self.params, y0))
        self.law.reset()
        self.u_prev: Any = 0.0  # the command of the previous sample (acting now when delay = 1)
        self.u_acting: Any = 0.0  # the torque the observer was last fed (what a skipped period keeps acting)
        self.u_f: Any = 0.0  # low-pass state
        self.u_law: Any = 0.0  # unshaped law output of the last step
        self.xhat: tuple[Any, ...] = self.observer.xh  # estimate of x(t_k) before the update
        self.dhat: Any = 0.0
        self.recovery.reset()

    def __call__(self, k: int, y: Any, x_true: tuple[Any, ...] | None = None,
                 d_true: tuple[Any, Any] | None = None, motor: Any = None) -> Any:
        """Sample k (t_k = k T) with link angle y [rad] -> torque command [N m].

        ``y`` None: no sample arrived this period; the observer coasts on its own prediction (no correction) and
        the law runs on it. ``x_true``/``d_true`` (offline diagnostic only): the law gets the true states and
        disturbances. ``motor``: the motor angle of the same sample [rad], used when the observer measures both
        encoders (``uses_motor``; None there: the observer's own prediction, no correction from it).
        """
        return self._advance(k, y, x_true, d_true, True, motor)

    def reference_at(self, k: int) -> tuple[float, ...]:
        """The reference this step tracks at sample k (x1d and its four derivatives at t_k = k T), as the loop's
        following-error watchdog reads it before the step runs: the one the step evaluated for that sample already
        (the predictor's law ran on sample k's reference at sample k - 1), else evaluated now and kept for the
        step. Each sample's reference is evaluated once."""
        if k != self._ref_k:
            self._ref_k, self._ref = k, self.reference(k * self.T)
        return self._ref

    def _reference(self, k: int, t: Any) -> tuple[Any, ...]:
        """Sample k's reference at instant ``t`` for the law (traced runs: evaluated on every call)."""
        if not self.track_steps:
            return self.reference(t)
        if k != self._ref_k:
            self._ref_k, self._ref = k, self.reference(t)
        return self._ref

    def coast(self, k: int) -> None:
        """Period k passed with no SYNC at all (the loop overran and skipped it): nothing is sent.

        A drive applies a received command only at the next SYNC, so over the skipped period it still holds the
        torque that was acting before, not the last command; the observer predicts under that torque. The law
        and the low-pass run on the prediction and their outputs are dropped, so that their filters stay on the
        plant's time. The last command stays pending: it acts from the next SYNC.
        """
        self._advance(k, None, None, None, False)

    def _advance(self, k: int, y: Any, x_true: tuple[Any, ...] | None, d_true: tuple[Any, Any] | None,
                 command: bool, motor: Any = None) -> Any:
        obs, rec = self.observer, self.recovery
        prior = obs.xh
        if y is None or not command:
            rec.coasted()
        elif rec.coasting:  # the first measurement after a gap: corrected with the gains made for its length
            obs.use_gap(rec.resumed(y, prior[0]))
        offset = self.sample_offset if y is not None and command else 0.0  # a coasted period has no instant
        if y is None:
            y = prior[0]
            motor = None
        if self.uses_motor:  # a coasted period or a missing motor angle: its prediction (zero innovation)
            obs.y_motor = prior[2] if motor is None or not command else motor
        t = k * self.T
        updated = self.delay == 1 and self.delay_aware
        if updated:  # the torque acting over [t_k, t_{k+1}): applied at this SYNC, or still held (no SYNC)
            acting = self.u_prev if command else self.u_acting
            obs.update(y, acting, offset)
            self.u_acting = acting
        if x_true is not None:
            r, x1, xs = self.reference(t), y, x_true
        elif self.predictor:
            xs = obs.xh
            r, x1 = self._reference(k + 1, t + self.T), xs[0]
        else:
            r, x1, xs = self._reference(k, t), y, prior
        d1, d2 = d_true if d_true is not None else (obs.d1_hat, obs.d2_hat)
        u = self.law(r, x1, xs, d1, d2)
        self.u_law = u
        if self.lowpass_a:
            u = self.u_f = self.lowpass_a * self.u_f + (1.0 - self.lowpass_a) * u
        ops = self.ops
        u = ops.clip(u, -self.u_max, self.u_max)
        if rec.recovering and command:  # re-acquiring after a gap: no torque kick from the first corrections
            u = rec.bound(u, self.u_prev, ops)
        if self.ramp_rate and k * self.ramp_rate < 1.0:  # the enable ramp: 0 at k = 0, 1 from torque_ramp on
            u = u * (k * self.ramp_rate)
        if self.quantise:
            u = self.scaling.quantise_torque(u, ops)
        if not updated:
            acting = u if command else self.u_acting
            obs.update(y, acting, offset)
            self.u_acting = acting
        if rec.after_gap:
            obs.use_gap(0)
        if command:
            rec.commanded(u, self.u_prev)
            self.xhat = prior if offset == 0.0 else obs.moved(prior, offset, self.u_acting)  # x at the sample's instant
            self.u_prev = u
            self.dhat = obs.lumped_hat()
        return u

    def predicted_link(self) -> float:
        """The observer's prediction of the link angle at the next sample [rad] (what the sample is gated on)."""
        return float(self.observer.xh[0])

    def diverged(self) -> Any:
        """The observer's estimate or the last law output beyond the config's sane bounds, or not finite: what
        a controller that sees only the bus can tell of a divergence (the offline run checks the plant too)."""
        return beyond_bounds(self.observer.xh, self.u_law, self.divergence, self.ops)

    # --- full state, for the linearised stability check -------------------------------------------------
    def state_vector(self) -> list[Any]:
        """Observer, law, last command and (when on) low-pass state, as one flat list."""
        tail = [self.u_prev, self.u_f] if self.lowpass_a else [self.u_prev]
        return [*self.observer.state_vector(), *self.law.state_vector(), *tail]

    def load_state_vector(self, v: list[Any]) -> None:
        self.observer.load_state_vector(v[:8])
        n = len(self.law.state_vector())
        self.law.load_state_vector(v[8:8 + n])
        self.u_prev = v[8 + n]
        if self.lowpass_a:
            self.u_f = v[9 + n]


def build_control_step(cfg: RunConfig, name: str, quantise: bool = True) -> ControlStep:
    """The step a real-time loop runs for controller ``name``: torque quantised to the drive's LSB, and the
    observer's gains for the first sample after a gap made for every gap up to ``supervision.max_missed`` periods,
    at most :data:`GAP_GAINS_MAX` (longer gaps take the regular gains; docs/explanation/freshness.md, "The observer
    after a gap")."""
    if name not in cfg.controllers:
        raise ConfigError(f"controllers.{name}: no such controller (have: {', '.join(cfg.controllers)})")
    if cfg.controllers[name].true_states:
        raise ConfigError(f"controllers.{name}.true_states: a diagnostic for offline runs only")
    return ControlStep(cfg, name, quantise, gaps=min(max(cfg.supervision.max_missed, 1), GAP_GAINS_MAX))
