"""Discrete iterative learning observer (ILO, eq. 7 of the paper) and its pole-placement design.

    e_k      = y_k - xh1_k
    gamma_k  = mu1 gamma_{k-1} + mu2 e_k
    xh_{k+1} = Phi xh_k + Gam [ B u_k + xi(xh_k) + F(xh4_k) + L e_k + gamma_k ]

Phi = expm(A T), Gam = int_0^T expm(A s) ds (exact ZOH of the linear part, nonlinear terms held over T).
``xi(x) = (0, a22 sin x1, 0, 0)``; ``F(x4) = (0, 0, 0, b41 f(x4))`` only when the friction model is in the
observer (the paper leaves it in the disturbance). Estimates: d1_hat = gamma[1], d2_hat = gamma[3]; only the
lumped ``d2 + (I/J) d1`` is observable from y = q1.

Two encoders (``observer.measure: [link, motor]``): y_k = (q1, q2) and e_k = y_k - C xh_k is a 2-vector (C selects
xh1 and xh3), L and mu2 are 4x2. The same law; its design (:func:`design_ilo2`) learns on two channels, the
matched one and the link side (mu1 = diag(0, 1, 0, 1)): with both angles measured d1 and d2 are observable apart,
and the single matched state with a second measurement row left the P15 loop unstable (issue 11).
"""

from __future__ import annotations

import threading
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexrt.control.linear import compile_affine, zoh
from flexrt.model.plant import Coefficients, PlantParams, friction
from flexrt.ops import SCALAR, Ops

C_ROW = np.array([[1.0, 0.0, 0.0, 0.0]])
C_TWO = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # link q1 and motor q2


def linear_part(c: Coefficients) -> np.ndarray:
    """A of eq. 6 (nominal model, gravity and friction excluded)."""
    return np.array([[0.0, 1.0, 0.0, 0.0], [c.a21, 0.0, c.a23, 0.0], [0.0, 0.0, 0.0, 1.0], [c.a41, 0.0, c.a42, 0.0]])


@dataclass(frozen=True)
class IloGains:
    """L (4), mu1 (4x4), mu2 (4) of eq. 7, in the discrete form above (units follow from e in rad); with two
    encoders L and mu2 are 4x2 (columns: link, motor innovation)."""

    L: np.ndarray
    mu1: np.ndarray
    mu2: np.ndarray

    @staticmethod
    def of(L: Any, mu1: Any, mu2: Any) -> IloGains:
        m1 = np.asarray(mu1, dtype=float)
        if m1.ndim == 1:
            m1 = np.diag(m1)
        L_ = np.asarray(L, dtype=float)
        L_ = L_.reshape(4) if L_.size == 4 else L_.reshape(4, 2)
        mu2_ = np.asarray(mu2, dtype=float)
        mu2_ = mu2_.reshape(4) if mu2_.size == 4 else mu2_.reshape(4, 2)
        return IloGains(L_, m1.reshape(4, 4), mu2_)

    @property
    def outputs(self) -> int:
        """How many angles the observer measures: 1 (link) or 2 (link, motor)."""
        return 1 if self.L.ndim == 1 else 2


def error_system(c: Coefficients, T: float, g: IloGains) -> np.ndarray:
    """Linear error dynamics of z_k = [x~_k; -gamma_{k-1}]: F - K [C 0] (8x8); C is the link row, or the link and
    motor rows with two encoders."""
    Phi, Gam = zoh(linear_part(c), np.eye(4), T)
    F = np.block([[Phi, Gam @ g.mu1], [np.zeros((4, 4)), g.mu1]])
    m = g.outputs
    L, mu2 = g.L.reshape(4, m), g.mu2.reshape(4, m)
    K = np.vstack([Gam @ (L + mu2), mu2])
    H = np.concatenate([C_ROW if m == 1 else C_TWO, np.zeros((m, 4))], axis=1)
    return F - K @ H


def spectral_radius(c: Coefficients, T: float, g: IloGains) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(error_system(c, T, g)))))


def butterworth_poles(radius: float, n: int = 5) -> np.ndarray:
    """n continuous-time Butterworth poles of the given radius [rad/s]."""
    k = np.arange(n)
    return radius * np.exp(1j * (np.pi / 2 + (2 * k + 1) * np.pi / (2 * n)))


def design_poles(pattern: str, radius: float = 0.0, poles: tuple[complex, ...] = (), n: int = 5) -> np.ndarray:
    """The n continuous-time poles of a design (5: link only; 6: two encoders, two learning channels)."""
    if pattern == "coincident":
        return np.full(n, -radius, dtype=complex)
    if pattern == "butterworth":
        return butterworth_poles(radius, n)
    return np.asarray(poles, dtype=complex)


def design_ilo(c: Coefficients, T: float, poles_s: np.ndarray, channel: int = 4) -> IloGains:
    """Place the 5 poles of the single-channel ILO error system at z = exp(s T) (Ackermann).

    One learning channel (state index ``channel``, 1-based) with mu1 = 1 there makes the observer a discrete
    linear extended-state observer. Returns mu2 = K_gamma e_c and L = Gam^-1 K_x - mu2.
    """
    if len(poles_s) != 5:
        raise ValueError("the single-channel ILO has 5 poles")
    Phi, Gam = zoh(linear_part(c), np.eye(4), T)
    ec = np.zeros(4)
    ec[channel - 1] = 1.0
    F = np.zeros((5, 5))
    F[:4, :4] = Phi
    F[:4, 4] = Gam @ ec
    F[4, 4] = 1.0
    H = np.eye(1, 5)
    z = np.exp(np.asarray(poles_s, dtype=complex) * T)
    coeffs = np.real(np.poly(z))  # desired characteristic polynomial
    # Ackermann for the observer: K = phi(F) O^-1 e_n
    obs = np.vstack([H @ np.linalg.matrix_power(F, i) for i in range(5)])
    phiF = _polyval_matrix(coeffs, F)
    en = np.zeros((5, 1))
    en[4, 0] = 1.0
    K = phiF @ np.linalg.solve(obs, en)
    kx, kg = K[:4, 0], float(K[4, 0])
    mu2 = kg * ec
    L = np.linalg.solve(Gam, kx) - mu2
    return IloGains(L=L, mu1=np.diag(ec), mu2=mu2)


LEARN_TWO = (2, 4)  # two encoders: the link-side and the matched learning channels


_DESIGNS: dict[tuple[Any, ...], IloGains] = {}  # design_ilo2's results by their inputs
DESIGNS_KEPT = 256
_DESIGNS_LOCK = threading.Lock()


def design_ilo2(c: Coefficients, T: float, poles_s: np.ndarray) -> IloGains:
    """:func:`place_ilo2`, remembered for the same model, period and poles: its robust placement iterates (~0.3 s),
    and a check builds the same nominal observer for each of its 17 plants. Each call gets its own arrays."""
    key = (c.a21, c.a22, c.a23, c.a41, c.a42, c.b41, T, tuple(complex(p) for p in np.ravel(poles_s)))
    with _DESIGNS_LOCK:  # the Monte Carlo builds steps in two threads: one placement, no warnings-filter race
        try:
            hash(key)
        except TypeError:  # per-sample coefficient arrays: not remembered
            return place_ilo2(c, T, poles_s)
        g = _DESIGNS.get(key)
        if g is None:
            if len(_DESIGNS) >= DESIGNS_KEPT:
                _DESIGNS.clear()
            g = _DESIGNS[key] = place_ilo2(c, T, poles_s)
    return IloGains(g.L.copy(), g.mu1.copy(), g.mu2.copy())


def place_ilo2(c: Coefficients, T: float, poles_s: np.ndarray) -> IloGains:
    """Place the 6 poles of the two-encoder ILO error system at z = exp(s T).

    Measured: link q1 and motor q2; learning states on channels 2 (link side, d1) and 4 (matched, d2), mu1 = 1
    there. The augmented pair (F6, H6) has two outputs, so the gain is not unique: it is scipy's robust pole
    placement (Kautz-Nichols / Tits-Yang, ``place_poles``) on the dual, which places the poles (to the conditioning of
    the pair: at absurd model values, e.g. I = 1e-9 kg m^2, not exactly; ``flexrt check`` reports what was reached)
    and picks well-conditioned eigenvectors. Poles of multiplicity > 2 cannot be placed with two outputs; Butterworth
    poles are distinct. Returns mu2 = E K_gamma (4x2) and L = Gam^-1 K_x - mu2 (4x2).
    """
    from scipy.signal import place_poles

    if len(poles_s) != 6:
        raise ValueError("the two-encoder ILO has 6 poles")
    Phi, Gam = zoh(linear_part(c), np.eye(4), T)
    E = np.zeros((4, 2))
    for j, ch in enumerate(LEARN_TWO):
        E[ch - 1, j] = 1.0
    F = np.zeros((6, 6))
    F[:4, :4] = Phi
    F[:4, 4:] = Gam @ E
    F[4:, 4:] = np.eye(2)
    H = np.zeros((2, 6))
    H[:, :4] = C_TWO
    z = _conjugate_exact(np.exp(np.asarray(poles_s, dtype=complex) * T))
    with warnings.catch_warnings():  # YT's eigenvector-conditioning iteration may stop short: the poles are exact
        warnings.simplefilter("ignore", UserWarning)
        K = place_poles(F.T, H.T, z, method="YT", maxiter=100).gain_matrix.T  # eig(F - K H) = z
    kx, kg = K[:4, :], K[4:, :]
    mu2 = E @ kg
    L = np.linalg.solve(Gam, kx) - mu2
    return IloGains(L=L, mu1=E @ E.T, mu2=mu2)


def _conjugate_exact(z: np.ndarray) -> np.ndarray:
    """Discrete poles with exact conjugate pairs (exp rounds a pair's halves apart in the last bit) and real poles
    exactly real, as the placement requires; an unpaired complex pole is an error."""
    tol = 1e-9
    real = [complex(v.real) for v in z if abs(v.imag) <= tol]
    upper = [v for v in z if v.imag > tol]
    if len(real) + 2 * len(upper) != len(z):
        raise ValueError("complex observer poles must come in conjugate pairs")
    return np.array([*real, *upper, *(np.conj(v) for v in upper)], dtype=complex)


def _polyval_matrix(coeffs: np.ndarray, F: np.ndarray) -> np.ndarray:
    out = np.zeros_like(F)
    for a in coeffs:  # Horner
        out = out @ F + a * np.eye(F.shape[0])
    return out


class Ilo:
    """The observer's state and update, for floats or (with the array ops) one value per Monte Carlo sample.

    State: ``xh`` (q1, dq1, q2, dq2) [rad, rad/s], the estimate for the time of the next sample, and ``gamma``,
    the learning state (its entries 2 and 4 are d1_hat, d2_hat [rad/s^2]). ``params`` is the nominal model the
    observer knows; ``T`` [s] its sample period.
    """

    def __init__(self, params: PlantParams, T: float, gains: IloGains, friction_in_model: bool, ops: Ops = SCALAR):
        self.params = params
        self.coeff = params.coefficients()
        self.T = T
        self.gains = gains
        self.friction_in_model = friction_in_model
        self.ops = ops
        Phi, Gam = zoh(linear_part(self.coeff), np.eye(4), T)
        self._propagate = compile_affine(Phi, Gam)  # (xh, w) -> Phi xh + Gam w
        self.two = gains.outputs == 2  # link and motor measured (fixed at construction: no branch per sample)
        m = gains.outputs
        self._learn = compile_affine(gains.mu1, gains.mu2.reshape(4, m))  # (gamma, e) -> mu1 gamma + mu2 e
        if self.two:
            self._inject = compile_affine(gains.L.reshape(4, 2))  # (e_link, e_motor) -> L e
        self._L = tuple(float(v) for v in gains.L) if not self.two else ()
        self.y_motor: Any = 0.0  # the motor angle of the next sample [rad] (two encoders; set before update)
        self.reset()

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
