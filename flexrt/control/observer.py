"""Discrete iterative learning observer (ILO, eq. 7 of the paper); its pole-placement design is
:mod:`flexrt.control.ilodesign`.

    e_k      = y_k - xh1_k
    gamma_k  = mu1 gamma_{k-1} + mu2 e_k
    xh_{k+1} = Phi xh_k + Gam [ B u_k + xi(xh_k) + F(xh4_k) + L e_k + gamma_k ]

Phi = expm(A T), Gam = int_0^T expm(A s) ds (exact ZOH of the linear part, nonlinear terms held over T).
``xi(x) = (0, a22 sin x1, 0, 0)``; ``F(x4) = (0, 0, 0, b41 f(x4))`` only when the friction model is in the
observer (the paper leaves it in the disturbance). Estimates: d1_hat = gamma[1], d2_hat = gamma[3]; only the
lumped ``d2 + (I/J) d1`` is observable from y = q1.

Two encoders (``observer.measure: [link, motor]``): y_k = (q1, q2) and e_k = y_k - C xh_k is a 2-vector (C selects xh1
and xh3), L and mu2 are 4x2. The same law; its design (:func:`~flexrt.control.ilodesign.design_ilo2`) learns on two
channels, the matched one and the link side (mu1 = diag(0, 1, 0, 1)): with both angles measured d1 and d2 are observable
apart, and the single matched state with a second measurement row left the P15 loop unstable (issue 11).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexrt.control.ilodesign import IloGains, linear_part
from flexrt.control.linear import compile_affine, zoh
from flexrt.model.plant import PlantParams, friction
from flexrt.ops import SCALAR, Ops


class Ilo:
    """The observer's state and update, for floats or (with the array ops) one value per Monte Carlo sample.

    State: ``xh`` (q1, dq1, q2, dq2) [rad, rad/s], the estimate for the time of the next sample, and ``gamma``,
    the learning state (its entries 2 and 4 are d1_hat, d2_hat [rad/s^2]). ``params`` is the nominal model the
    observer knows; ``T`` [s] its sample period.
    """

    def __init__(self, params: PlantParams, T: float, gains: IloGains, friction_in_model: bool, ops: Ops = SCALAR,
                 after_gap: tuple[IloGains, ...] = ()):
        self.params = params
        self.coeff = params.coefficients()
        self.T = T
        self.gains = gains
        self.friction_in_model = friction_in_model
        self.ops = ops
        Phi, Gam = zoh(linear_part(self.coeff), np.eye(4), T)
        self._propagate = compile_affine(Phi, Gam)  # (xh, w) -> Phi xh + Gam w
        self.two = gains.outputs == 2  # link and motor measured (fixed at construction: no branch per sample)
        # the correction's maps, for the regular gains and (entry n) for the first sample after n coasted periods
        self._corrections = tuple(self._compiled(g) for g in (gains, *after_gap[1:]))
        self._learn, self._inject, self._L = self._corrections[0]
        self.y_motor: Any = 0.0  # the motor angle of the next sample [rad] (two encoders; set before update)
        self.reset()

    def _compiled(self, g: IloGains) -> tuple[Any, Any, tuple[float, ...]]:
        m = g.outputs
        learn = compile_affine(g.mu1, g.mu2.reshape(4, m))  # (gamma, e) -> mu1 gamma + mu2 e
        inject = compile_affine(g.L.reshape(4, 2)) if self.two else None  # (e_link, e_motor) -> L e
        return learn, inject, (tuple(float(v) for v in g.L) if not self.two else ())

    @property
    def gaps(self) -> int:
        """The longest gap [coasted periods] with gains of its own (:func:`~flexrt.control.ilodesign.gap_gains`)."""
        return len(self._corrections) - 1

    def use_gap(self, n: int) -> None:
        """Correct the next sample with the gains for one after ``n`` coasted periods; 0, or a gap longer than the
        longest designed: the regular gains (docs/explanation/freshness.md, "The observer after a gap"). A coasted
        update corrects nothing, so it is the same with any of them."""
        c = self._corrections
        self._learn, self._inject, self._L = c[n] if n < len(c) else c[0]

    def reset(self, x0: tuple[Any, ...] = (0.0, 0.0, 0.0, 0.0)) -> None:
        self.xh: tuple[Any, ...] = tuple(x0)
        self.gamma: tuple[Any, ...] = (0.0, 0.0, 0.0, 0.0)

    def update(self, y: Any, u: Any, offset: float = 0.0) -> None:
        """Take sample y [rad] at t and the torque u [N m] acting over [t, t + T); ``xh`` becomes the prediction
        for t + T and ``gamma`` the learning state of sample t. Call once per sample period, in order.

        ``offset`` [s]: y was taken at t + offset, off the grid (a time-stamped sample): the innovation compares it
        with the estimate moved there, xh1 + offset xh2 (measurement-time correction, docs/design.md "Time-stamped
        samples"); 0 is the grid, bit for bit the update without it."""
        if self.two:
            self._update_two(y, u, offset)
            return
        xh1, xh2, xh3, xh4 = self.xh
        e = y - xh1 if offset == 0.0 else y - (xh1 + offset * xh2)
        g = self._learn(*self.gamma, e)
        c = self.coeff
        L0, L1, L2, L3 = self._L
        if self.friction_in_model:
            w3 = c.b41 * (u + friction(xh4, self.params, self.ops)) + L3 * e + g[3]
        else:
            w3 = c.b41 * u + L3 * e + g[3]
        self.xh = self._propagate(
            xh1, xh2, xh3, xh4, L0 * e + g[0], c.a22 * self.ops.sin(xh1) + L1 * e + g[1], L2 * e + g[2], w3
        )
        self.gamma = g

    def _update_two(self, y: Any, u: Any, offset: float) -> None:
        """:meth:`update` with both encoders: the link angle ``y`` and the motor angle ``self.y_motor`` [rad]."""
        xh1, xh2, xh3, xh4 = self.xh
        if offset == 0.0:
            e, em = y - xh1, self.y_motor - xh3
        else:
            e, em = y - (xh1 + offset * xh2), self.y_motor - (xh3 + offset * xh4)
        g = self._learn(*self.gamma, e, em)
        le = self._inject(e, em)
        c = self.coeff
        tau = u + friction(xh4, self.params, self.ops) if self.friction_in_model else u
        self.xh = self._propagate(xh1, xh2, xh3, xh4, le[0] + g[0], c.a22 * self.ops.sin(xh1) + le[1] + g[1],
                                  le[2] + g[2], c.b41 * tau + le[3] + g[3])
        self.gamma = g

    def moved(self, x: tuple[Any, ...], dt: float, u: Any) -> tuple[Any, ...]:
        """The estimate ``x`` of the state at t moved to t + ``dt`` [s] under torque ``u`` [N m], to first order
        along the observer's model (disturbance estimates included): x + dt f(x, u)."""
        x1, x2, x3, x4 = x
        c = self.coeff
        tau = u + friction(x4, self.params, self.ops) if self.friction_in_model else u
        acc1 = c.a21 * x1 + c.a22 * self.ops.sin(x1) + c.a23 * x3 + self.gamma[1]
        acc2 = c.a41 * x1 + c.a42 * x3 + c.b41 * tau + self.gamma[3]
        return (x1 + dt * x2, x2 + dt * acc1, x3 + dt * x4, x4 + dt * acc2)

    @property
    def d1_hat(self) -> Any:
        return self.gamma[1]

    @property
    def d2_hat(self) -> Any:
        return self.gamma[3]

    def lumped_hat(self) -> Any:
        """Estimate of the lumped matched disturbance d2 + (I/J) d1 [rad/s^2]."""
        return self.gamma[3] + (self.params.I / self.params.J) * self.gamma[1]

    def state_vector(self) -> list[float]:
        return [*self.xh, *self.gamma]

    def load_state_vector(self, v: list[float]) -> None:
        self.xh = tuple(v[:4])
        self.gamma = tuple(v[4:8])
