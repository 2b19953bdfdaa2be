"""Single flexible-joint arm, eq. 1 of Yang et al. 2018, with the static friction model of eq. 2.

State ``x = (q1, dq1, q2, dq2)``: link angle [rad], link rate [rad/s], motor angle [rad], motor rate [rad/s].

    I q1'' + M g L sin(q1) + K (q1 - q2) = 0
    J q2'' - K (q1 - q2) = tau_u + tau_d + f(q2')
    f(v) = -a1 tanh(c1 v) - a2 [tanh(c2 v) - tanh(c3 v)]

The torque is held constant over each :meth:`Plant.advance` call (zero-order hold, as a drive does between
SYNCs); the disturbance is evaluated continuously at each RK4 stage. The functions here are pure: states are
4-tuples returned anew, never mutated. Values are floats, or numpy arrays (one plant per entry) with the array
backend of :mod:`flexrt.ops`.

The true plant may depart from this model (:mod:`flexrt.config.trueplant`): a torque gain on the command, and
unmodelled modes (:class:`Mode`) that add two states each after the four above, a drive-train mode (gearbox
output angle and rate q_g, dq_g: the joint's spring acts on q_g, the motor encoder reads the rotor q2) and a link
mode (tip angle and rate q_t, dq_t, beyond the link encoder, which reads q1):

    J_r q2'' = tau_u + tau_d + f(q2') + K_t (q_g - q2) + c_t (q_g' - q2')      J_r = (1 - r) J
    J_g q_g'' = K (q1 - q_g) - K_t (q_g - q2) - c_t (q_g' - q2')               J_g = r J
    I_1 q1'' = -M g L sin(q1) - K (q1 - q_g) - K_l (q1 - q_t) - c_l (q1' - q_t')
    I_2 q_t'' = K_l (q1 - q_t) + c_l (q1' - q_t')
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from flexrt.ops import SCALAR, Ops

State = tuple[Any, Any, Any, Any]


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters in SI units. ``c2`` is missing in the paper; 15 gives the Stribeck hump."""

    I: float = 1.35e-4  # link inertia [kg m^2]
    J: float = 2.16e-3  # motor inertia [kg m^2]
    K: float = 7.47  # joint stiffness [N m/rad]
    M: float = 0.2  # link mass [kg]
    L: float = 0.02  # link length to centre of mass [m]
    g: float = 9.8  # gravity [m/s^2]
    a1: float = 0.0163  # friction level [N m]
    a2: float = 0.00811  # Stribeck level [N m]
    c1: float = 15.0  # friction shape [s/rad]
    c2: float = 15.0
    c3: float = 1.5

    @property
    def mgl(self) -> float:
        return self.M * self.g * self.L

    def perturbed(self, dI: float, dJ: float, dK: float, dMgL: float) -> PlantParams:
        """Relative perturbation of I, J, K and M g L (``0.15`` = +15 %); friction unchanged."""
        return replace(self, I=self.I * (1 + dI), J=self.J * (1 + dJ), K=self.K * (1 + dK), M=self.M * (1 + dMgL))

    def coefficients(self) -> Coefficients:
        return Coefficients.of(self.I, self.J, self.K, self.mgl)


@dataclass(frozen=True)
class Coefficients:
    """State-space coefficients of eq. 3 (may hold numpy arrays, one entry per sample).

    a21 = -K/I, a22 = -MgL/I, a23 = K/I, a41 = K/J, a42 = -K/J [1/s^2]; b41 = 1/J [1/(kg m^2)].
    """

    a21: Any
    a22: Any
    a23: Any
    a41: Any
    a42: Any
    b41: Any

    @staticmethod
    def of(I: Any, J: Any, K: Any, mgl: Any) -> Coefficients:
        return Coefficients(a21=-K / I, a22=-mgl / I, a23=K / I, a41=K / J, a42=-K / J, b41=1.0 / J)


def friction(v: Any, p: PlantParams, ops: Ops = SCALAR) -> Any:
    """Resistive friction torque f(v) of eq. 2 [N m] at motor rate v [rad/s]; odd in v, f(0) = 0.

    The one definition of the friction law: the true plant, the observer's model, both control laws' friction
    compensation and the true-disturbance trace all call it, so they cannot disagree. ``v`` is a float with
    :data:`~flexrt.ops.SCALAR` or an array (one entry per Monte Carlo plant) with :data:`~flexrt.ops.ARRAY`;
    ``p`` supplies a1, a2 [N m] and c1, c2, c3 [s/rad].
    """
    tanh = ops.tanh
    return -p.a1 * tanh(p.c1 * v) - p.a2 * (tanh(p.c2 * v) - tanh(p.c3 * v))


def energy(x: State, p: PlantParams) -> float:
    """Stored energy [J] of the frictionless, unforced plant (conserved when f = tau = 0, gravity off)."""
    q1, w1, q2, w2 = x
    return 0.5 * p.I * w1 * w1 + 0.5 * p.J * w2 * w2 + 0.5 * p.K * (q1 - q2) ** 2 + p.mgl * (1.0 - math.cos(q1))


@dataclass(frozen=True)
class Mode:
    """An unmodelled mode: the share ``fraction`` of an inertia beyond a spring ``stiffness`` [N m/rad] and a damper
    ``damping`` [N m s/rad] (the damper of a free-free mode of the given frequency and damping ratio)."""

    fraction: float
    stiffness: float
    damping: float

    @staticmethod
    def of(omega: float, zeta: float, fraction: float, inertia: float) -> Mode:
        """The mode whose two inertias (1 - fraction, fraction) x ``inertia`` [kg m^2] swing against each other at
        ``omega`` [rad/s] with damping ratio ``zeta``: k = omega^2 m_eff, c = 2 zeta omega m_eff,
        m_eff = fraction (1 - fraction) inertia."""
        m_eff = fraction * (1.0 - fraction) * inertia
        return Mode(fraction, omega * omega * m_eff, 2.0 * zeta * omega * m_eff)


def joint_frequency(p: PlantParams) -> float:
    """The flexible joint's free-free frequency sqrt(K (1/I + 1/J)) [rad/s] (the unit of a mode's frequency ratio)."""
    return math.sqrt(p.K * (1.0 / p.I + 1.0 / p.J))


class Plant:
    """The true plant: RK4 with the torque held, ``substep`` the largest integration step [s].

    ``I, J, K, mgl`` may be numpy arrays (one plant per Monte Carlo sample) when ``ops`` is the array backend;
    they override ``params``, whose friction (a1, a2, c1..c3) every plant shares. ``disturbance(t)`` is the
    torque tau_d [N m] on the motor (None: zero). ``torque_gain`` multiplies the torque the plant receives;
    ``drive_train`` and ``link_mode`` add their states (module docstring), each plant's inertias split by their
    fractions, their springs and dampers shared.
    """

    def __init__(
        self,
        params: PlantParams,
        substep: float,
        disturbance: Callable[[float], float] | None = None,
        ops: Ops = SCALAR,
        I: Any = None,
        J: Any = None,
        K: Any = None,
        mgl: Any = None,
        torque_gain: float = 1.0,
        drive_train: Mode | None = None,
        link_mode: Mode | None = None,
    ) -> None:
        if substep <= 0:
            raise ValueError("substep must be positive")
        self.params = params
        self.substep = substep
        self.ops = ops
        self.disturbance = disturbance or (lambda t: 0.0)
        self.I = params.I if I is None else I
        self.J = params.J if J is None else J
        self.K = params.K if K is None else K
        self.mgl = params.mgl if mgl is None else mgl
        self.torque_gain = torque_gain
        self.drive_train = drive_train
        self.link_mode = link_mode
        self.n_states = 4 + 2 * (drive_train is not None) + 2 * (link_mode is not None)
        self._inv_i = 1.0 / self.I
        self._inv_j = 1.0 / self.J
        if drive_train is not None:
            self._inv_jr = 1.0 / (self.J * (1.0 - drive_train.fraction))
            self._inv_jg = 1.0 / (self.J * drive_train.fraction)
        if link_mode is not None:
            self._inv_i1 = 1.0 / (self.I * (1.0 - link_mode.fraction))
            self._inv_i2 = 1.0 / (self.I * link_mode.fraction)
        self._simple = self.n_states == 4 and torque_gain == 1.0

    def initial(self, x0: tuple[float, ...]) -> State:
        """The full state of a start at the model's ``x0`` (q1, dq1, q2, dq2): each mode's inertia with its own
        (gearbox output at the rotor, tip at the link)."""
        x = tuple(float(v) for v in x0[:4])
        if self.drive_train is not None:
            x = (*x, x[2], x[3])
        if self.link_mode is not None:
            x = (*x, x[0], x[1])
        return x  # type: ignore[return-value]

    def derivative(self, x: State, t: float, u: Any) -> State:
        """dx/dt at state x, time t [s], motor torque u [N m] (disturbance added here)."""
        if not self._simple:
            return self._derivative_true(x, t, u)
        q1, w1, q2, w2 = x
        spring = self.K * (q1 - q2)
        f = friction(w2, self.params, self.ops)
        return (
            w1,
            (-spring - self.mgl * self.ops.sin(q1)) * self._inv_i,
            w2,
            (spring + u + self.disturbance(t) + f) * self._inv_j,
        )

    def advance(self, x: State, t: float, u: Any, duration: float) -> State:
        """Integrate from t [s] over ``duration`` [s] with torque u [N m] held; returns the state at t + duration.

        Fixed-step RK4 in ceil(duration / substep) equal steps (at least one), so a step is never longer than
        ``substep``; deterministic: the same arguments give the same bits.
        """
        n = max(1, math.ceil(duration / self.substep - 1e-9))
        h = duration / n
        if self.n_states != 4:
            return self._advance_n(x, t, u, n, h)
        f = self.derivative
        q1, w1, q2, w2 = x
        for i in range(n):
            ti = t + i * h
            k1 = f((q1, w1, q2, w2), ti, u)
            k2 = f((q1 + 0.5 * h * k1[0], w1 + 0.5 * h * k1[1], q2 + 0.5 * h * k1[2], w2 + 0.5 * h * k1[3]),
                   ti + 0.5 * h, u)
            k3 = f((q1 + 0.5 * h * k2[0], w1 + 0.5 * h * k2[1], q2 + 0.5 * h * k2[2], w2 + 0.5 * h * k2[3]),
                   ti + 0.5 * h, u)
            k4 = f((q1 + h * k3[0], w1 + h * k3[1], q2 + h * k3[2], w2 + h * k3[3]), ti + h, u)
            h6 = h / 6.0
            q1 = q1 + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            w1 = w1 + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            q2 = q2 + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            w2 = w2 + h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
        return (q1, w1, q2, w2)

    def _derivative_true(self, x: tuple[Any, ...], t: float, u: Any) -> tuple[Any, ...]:
        """dx/dt of the plant with its torque gain and modes (module docstring); the same terms as
        :meth:`derivative`'s where a mode is absent."""
        q1, w1, q2, w2 = x[0], x[1], x[2], x[3]
        tail: tuple[Any, ...] = ()
        i = 4
        torque = (u if self.torque_gain == 1.0 else u * self.torque_gain) + self.disturbance(t)
        torque = torque + friction(w2, self.params, self.ops)
        dt = self.drive_train
        if dt is None:
            spring = self.K * (q1 - q2)
            acc2 = (spring + torque) * self._inv_j
        else:
            qg, wg = x[i], x[i + 1]
            i += 2
            spring = self.K * (q1 - qg)
            train = dt.stiffness * (qg - q2) + dt.damping * (wg - w2)
            acc2 = (train + torque) * self._inv_jr
            tail = (wg, (spring - train) * self._inv_jg)
        lm = self.link_mode
        if lm is None:
            acc1 = (-spring - self.mgl * self.ops.sin(q1)) * self._inv_i
        else:
            qt, wt = x[i], x[i + 1]
            tip = lm.stiffness * (q1 - qt) + lm.damping * (w1 - wt)
            acc1 = (-spring - self.mgl * self.ops.sin(q1) - tip) * self._inv_i1
            tail = (*tail, wt, tip * self._inv_i2)
        return (w1, acc1, w2, acc2, *tail)

    def _advance_n(self, x: tuple[Any, ...], t: float, u: Any, n: int, h: float) -> tuple[Any, ...]:
        """:meth:`advance`'s RK4 for a state longer than four (the modes' states after the model's)."""
        f = self._derivative_true
        for i in range(n):
            ti = t + i * h
            k1 = f(x, ti, u)
            k2 = f(tuple(a + 0.5 * h * b for a, b in zip(x, k1, strict=True)), ti + 0.5 * h, u)
            k3 = f(tuple(a + 0.5 * h * b for a, b in zip(x, k2, strict=True)), ti + 0.5 * h, u)
            k4 = f(tuple(a + h * b for a, b in zip(x, k3, strict=True)), ti + h, u)
            h6 = h / 6.0
            x = tuple(a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4,
                                                                                          strict=True))
        return x

    def advance_held(self, x: State, t: float, pieces: list[tuple[float, Any]]) -> State:
        """Integrate over consecutive pieces (duration [s], torque [N m] held), from t [s]: a period whose torque
        changes inside it (a transport delay of a fraction of a period, :class:`~flexrt.model.delay.DelayLine`)."""
        for duration, u in pieces:
            x = self.advance(x, t, u, duration)
            t = t + duration
        return x

    def accelerations(self, x: State, t: float, u: Any) -> tuple[Any, Any]:
        """(q1'', q2'') [rad/s^2] of the true plant at x, t, u, used for the true lumped disturbance of the trace."""
        d = self.derivative(x, t, u)
        return d[1], d[3]
