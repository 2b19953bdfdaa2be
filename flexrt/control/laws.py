"""Control laws: the paper's command-filtered backstepping (cfb_paper), the working CFB-delta and the
sliding-mode backstepping baseline. Each law maps (reference, state estimate, disturbance estimate) to a
motor torque [N m]; filters and compensating signals are its own state. No I/O, no allocation growth.

Inputs of a law's ``__call__``:
    r      (r, r', r'', r''', r'''') reference [rad, rad/s, ...]
    x1     link angle used in e1 (the measurement, or the predicted angle) [rad]
    xh     state estimate (q1, dq1, q2, dq2)
    d1, d2 disturbance estimates of the observer [rad/s^2]

Contract: a call returns the unshaped law output [N m] (the caller low-passes, clamps and quantises it) and
advances the law's own state (command filters, compensating signals) by one sample period: call it exactly
once per sample, in order. ``reset`` returns to the state before the first call; ``state_vector`` /
``load_state_vector`` give and set that state as a flat list (for the linearised stability check).
"""

from __future__ import annotations

from typing import Any

from flexrt.control.command_filter import CommandFilters
from flexrt.model.plant import PlantParams, friction
from flexrt.ops import SCALAR, Ops


class CommandFilteredBackstepping:
    """Eq. 20-29 (``delta=False``, coupling = a23: the paper) or CFB-delta (``delta=True``, coupling = kappa).

    CFB-delta runs steps 2-4 on the spring deflection delta = x3 - x1 and its rate, and replaces a23 by kappa
    in eq. 26; see docs/design.md. ``T`` [s] is the sample period the filters are discretised for; with
    ``initialise`` the first call sets each filter to its beta (b_i,1c = b_i, b_i,2c = 0) before using it.
    """

    def __init__(self, params: PlantParams, T: float, k: tuple[float, ...], wn: float, zeta: float,
                 delta: bool, coupling: float, initialise: bool, ops: Ops = SCALAR):
        self.c = params.coefficients()
        self.p = params
        self.k = tuple(k)
        self.delta = delta
        self.coupling = coupling
        self.initialise = initialise
        self.ops = ops
        self.filters = CommandFilters(self.k, self.c.a23, wn, zeta, T)
        self.started = False

    def reset(self) -> None:
        self.filters.reset()
        self.started = False

    def __call__(self, r: tuple[float, ...], x1: Any, xh: tuple[Any, ...], d1: Any, d2: Any) -> Any:
        c, p, ops = self.c, self.p, self.ops
        k1, k2, k3, k4 = self.k
        s = self.filters.s
        xh1, xh2, xh3, xh4 = xh
        init = self.initialise and not self.started
        self.started = True
        # step 1
        e1 = x1 - r[0]
        b1 = -k1 * e1 + r[1]
        if init:
            s[0], s[1] = b1, 0.0 * b1
        v1 = e1 - s[6]
        # step 2 (beta2 is the commanded deflection for delta, the commanded motor angle for the paper)
        e2 = xh2 - s[0]
        sin1 = ops.sin(xh1)
        if self.delta:
            b2 = (-k2 * e2 + s[1] - c.a22 * sin1 - v1 - d1) / c.a23
        else:
            b2 = (-k2 * e2 + s[1] - c.a21 * xh1 - c.a22 * sin1 - v1 - d1) / c.a23
        if init:
            s[2], s[3] = b2, 0.0 * b2
        v2 = e2 - s[7]
        # step 3
        e3 = ((xh3 - xh1) if self.delta else xh3) - s[2]
        b3 = -k3 * e3 + s[3] - self.coupling * v2
        if init:
            s[4], s[5] = b3, 0.0 * b3
        v3 = e3 - s[8]
        # step 4
        f = friction(xh4, p, ops)
        if self.delta:
            e4 = (xh4 - xh2) - s[4]
            tau = (-k4 * e4 + s[5] + (c.a41 + c.a23) * (xh3 - xh1) + c.a22 * sin1 + d1 - d2 - v3) / c.b41 - f
        else:
            e4 = xh4 - s[4]
            tau = (-k4 * e4 + s[5] - c.a41 * xh1 - c.a42 * xh3 - v3 - d2) / c.b41 - f
        self.filters.advance(b1, b2, b3)
        return tau

    def state_vector(self) -> list[Any]:
        return list(self.filters.s)

    def load_state_vector(self, v: list[Any]) -> None:
        self.filters.s = list(v)
        self.started = True


class SlidingModeBackstepping:
    """Backstepping on the linearising chain z = (x1, x2, x2', x2'') with gains c, sliding variable s = e4.

    Equivalent control on the nominal model (friction included) plus -eta sgn(s) (or -eta sat(s/phi) with a
    boundary layer phi); no disturbance estimate (d1, d2 are ignored); states from the same observer. Stateless
    between calls: after a call ``s`` holds that call's sliding variable. ``switching = False`` drops the
    switching term (the stability check linearises without it).
    """

    def __init__(self, params: PlantParams, c: tuple[float, ...], eta: float, boundary_layer: float | None,
                 ops: Ops = SCALAR):
        self.coef = params.coefficients()
        self.p = params
        self.eta = eta
        self.phi = boundary_layer
        self.ops = ops
        self.switching = True  # the stability check linearises without the switching term
        self._gains = _chain_backstepping(tuple(c))

    def reset(self) -> None:
        pass

    def __call__(self, r: tuple[float, ...], x1: Any, xh: tuple[Any, ...], d1: Any, d2: Any) -> Any:
        co, p, ops = self.coef, self.p, self.ops
        _, xh2, xh3, xh4 = xh
        xh1 = xh[0]
        sin1, cos1 = ops.sin(xh1), ops.cos(xh1)
        z2 = xh2
        z3 = co.a23 * (xh3 - xh1) + co.a22 * sin1  # x2'
        z4 = co.a23 * (xh4 - xh2) + co.a22 * cos1 * xh2  # x2''
        f = friction(xh4, p, ops)
        x4dot = co.a41 * xh1 + co.a42 * xh3 + co.b41 * f  # without the torque
        drift = co.a23 * (x4dot - z3) + co.a22 * (cos1 * z3 - sin1 * xh2 * xh2)  # x2''' = drift + a23 b41 u
        eps1, eps2, eps3, eps4 = x1 - r[0], z2 - r[1], z3 - r[2], z4 - r[3]
        g1, g2, g3, g4, s1, s2, s3, s4 = self._gains
        z4dot_cmd = r[4] - (g1 * eps1 + g2 * eps2 + g3 * eps3 + g4 * eps4)
        s = s1 * eps1 + s2 * eps2 + s3 * eps3 + s4 * eps4
        u = (z4dot_cmd - drift) / (co.a23 * co.b41)
        if self.switching and self.eta > 0.0:
            u = u - self.eta * (ops.sign(s) if self.phi is None else ops.clip(s / self.phi, -1.0, 1.0))
        self.s = s
        return u

    def state_vector(self) -> list[Any]:
        return []

    def load_state_vector(self, v: list[Any]) -> None:
        pass


def _chain_backstepping(c: tuple[float, ...]) -> tuple[float, ...]:
    """Backstepping on a chain of 4 integrators with tracking errors eps_i = z_i - r^(i-1).

    Errors e_1 = eps_1, e_{i+1} = e_i' + e_{i-1} + c_i e_i make e_i' = e_{i+1} - e_{i-1} - c_i e_i; the last
    step asks e_4' = -e_3 - c_4 e_4. Returns the feedback weights g (z4' = r'''' - g . eps) and the weights of
    s = e_4 on eps.
    """
    n = 4

    def shift(v: list[float]) -> list[float]:  # d/dt of sum v_j eps_j = sum v_j eps_{j+1}
        return [0.0] + v[:-1]

    e = [[1.0, 0.0, 0.0, 0.0]]
    prev = [0.0] * n
    for i in range(n - 1):
        d = shift(e[i])
        nxt = [d[j] + prev[j] + c[i] * e[i][j] for j in range(n)]
        prev = e[i]
        e.append(nxt)
    # e4' = e4[0..2] . eps_{2..4} + e4[3] eps4'  ==  -e3 - c4 e4
    e4 = e[3]
    target = [-(e[2][j] + c[3] * e4[j]) for j in range(n)]
    d = shift(e4)  # contribution of eps_1..eps_3 derivatives, expressed on eps_2..eps_4
    # e4[3] * eps4' = target - d  ->  eps4' = (target - d) / e4[3], and z4' = r'''' + eps4'
    g = [-(target[j] - d[j]) / e4[3] for j in range(n)]
    return (*g, *e4)
