"""The arm behind the drive: the true plant with a holding brake, the two encoders, and the torque stage.

SI values inside (rad, rad/s, N m, s); counts and per-mille appear only in :meth:`Axis.encoders` and
:class:`TorqueStage`'s raw fields, converted with :class:`flexrt.model.scaling.Scaling`.
"""

from __future__ import annotations

import math

from flexrt.model.delay import DelayLine
from flexrt.model.noise import EncoderNoise
from flexrt.model.plant import Plant, State
from flexrt.model.scaling import TWO_PI, Scaling
from flexrt.protocol.codec import INT32_MAX, INT32_MIN


class Axis:
    """True plant held by a brake at ``x0`` until :meth:`release`; afterwards it always integrates.

    ``t`` is plant time [s] since the release (the time the disturbance ``tau_d(t)`` is evaluated at).
    With a fixed ``period`` [s] (the ``sync`` clock) :meth:`advance` runs whole periods (``dt`` rounded to a
    multiple, at least one); period k is ``plant.advance(x, k * period, tau, period)`` and then
    ``t = (k + 1) * period`` - computed, not accumulated, as an offline simulation indexes its samples.
    Without (``wall`` clock) each :meth:`advance` integrates the given ``dt`` and ``t`` accumulates.
    """

    def __init__(self, plant: Plant, scaling: Scaling, x0: tuple[float, ...], period: float | None = None,
                 extra_delay: float | None = None, noise: EncoderNoise | None = None) -> None:
        self.plant = plant
        self.scaling = scaling
        self.period = period
        self.x: State = plant.initial(x0)  # q1, dq1, q2, dq2, then the true plant's modes' states, if any
        # a true transport delay beyond the drive's own one period: the torque applied at a SYNC acts this many
        # periods later (counted in SYNC intervals on the wall clock); the encoders' noise [counts] at each latch
        self.delay = None if not extra_delay else DelayLine(extra_delay)
        self.noise = noise
        self.t = 0.0
        self.steps = 0  # plant steps since the release
        self.released = False
        self.healthy = True  # False once the state left the finite / 32-bit encoder range
        self._vel_scale = scaling.counts_per_rev_motor / TWO_PI
        self._last_counts = self._counts()

    def modes(self) -> tuple[float, float, float, float]:
        """The state beyond (q1, dq1, q2, dq2): the true plant's modes' (drive train, then link), NaN-padded to four
        (the record's ``modes`` field, :mod:`flexrt.recording.plant`)."""
        tail = self.x[4:]
        return (*tail, *(math.nan,) * (4 - len(tail)))  # type: ignore[return-value]

    def release(self) -> None:
        """Open the brake now: plant time starts at 0."""
        self.released = True
        self.t = 0.0
        self.steps = 0

    def advance(self, dt: float, tau: float) -> None:
        """Integrate ``dt`` [s] (whole periods if ``period`` is fixed) with motor torque ``tau`` [N m] held.

        Nothing happens while the brake holds or after the state left the encoder range.
        """
        if not self.released or not self.healthy:
            return
        if self.period is not None:
            for _ in range(max(1, round(dt / self.period))):
                self.x = self._integrate(self.steps * self.period, tau, self.period)
                self.steps += 1
            self.t = self.steps * self.period
        elif dt > 0.0:
            self.x = self._integrate(self.t, tau, dt)
            self.steps += 1
            self.t += dt

    def _integrate(self, t: float, tau: float, dt: float) -> State:
        if self.delay is None:
            return self.plant.advance(self.x, t, tau, dt)
        return self.plant.advance_held(self.x, t, self.delay.period(tau, dt))

    def encoders(self) -> tuple[int, int, int]:
        """(link counts for ``drive.link_position`` (e.g. 0x60E4:01), motor counts 0x6064, motor velocity 0x606C
        [counts/s]) of the state now.

        Link and motor positions are floor-quantised (``Scaling.link_counts`` / ``motor_counts``), the velocity
        rounded. A state that is not finite or does not fit in 32 bits marks the axis unhealthy (an encoder
        fault for the drive) and the last good counts are returned.
        """
        if self.healthy:
            try:
                self._last_counts = self._counts()
            except (ValueError, OverflowError):
                self.healthy = False
        return self._last_counts

    def _counts(self) -> tuple[int, int, int]:
        q1, q2, w2 = self.x[0], self.x[2], self.x[3]
        s = self.scaling
        if self.noise is not None:  # the latch's noise, in counts before the floor (flexrt.sim.closed_loop.sensed)
            n_link, n_motor = self.noise.at(self.steps)
            q1 = q1 + n_link * s.link_rad(1.0)
            q2 = q2 + n_motor * s.motor_rad(1.0)
        link = int(s.link_counts(q1))
        motor = int(s.motor_counts(q2))
        vel = int(round(w2 * self._vel_scale))
        for v in (link, motor, vel):
            if not INT32_MIN <= v <= INT32_MAX:
                raise OverflowError("encoder count out of 32-bit range")
        return link, motor, vel


class TorqueStage:
    """The drive's torque output: follows the target in Operation enabled, ramps to zero when stopping.

    ``applied`` [N m] is the torque acting on the motor; ``applied_raw`` its 0x6077 value [per-mille].
    """

    def __init__(self, scaling: Scaling, max_permille: int, slope_permille_s: int) -> None:
        self.scaling = scaling
        self.max_permille = max_permille  # 0x6072
        self.peak_permille: int | None = None  # the cap of the drive's peak current, where it has one (Nanotec 0x2031)
        self.slope_permille_s = slope_permille_s  # 0x6087
        self.applied = 0.0
        self.applied_raw = 0
        self.limited = False  # the last target was clamped by 0x6072

    def follow(self, target_raw: int) -> None:
        """Apply a target torque 0x6071 [per-mille], clamped to +-0x6072 (and the peak current's cap) and quantised to
        one LSB."""
        lim = self.max_permille if self.peak_permille is None else min(self.max_permille, self.peak_permille)
        raw = -lim if target_raw < -lim else (lim if target_raw > lim else target_raw)
        self.limited = raw != target_raw
        self.applied_raw = raw
        self.applied = self.scaling.torque_si(raw)

    def off(self) -> None:
        """Torque off at once (power stage disabled)."""
        self.applied = 0.0
        self.applied_raw = 0
        self.limited = False

    def ramp_down(self, dt: float) -> bool:
        """Reduce |torque| by the 0x6087 slope over ``dt`` [s]; True once it is zero (slope 0: at once)."""
        self.limited = False
        if self.applied == 0.0:
            return True
        step = self.slope_permille_s * dt * self.scaling.rated_torque / 1000.0
        if self.slope_permille_s <= 0 or step >= abs(self.applied):
            self.off()
            return True
        self.applied -= math.copysign(step, self.applied)
        self.applied_raw = int(round(self.applied * 1000.0 / self.scaling.rated_torque))
        return False
