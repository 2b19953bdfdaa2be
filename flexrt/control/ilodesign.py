"""The ILO's pole-placement design (the observer itself: :mod:`flexrt.control.observer`).

Poles in s (a Butterworth pattern of a radius, or given) mapped by the exact ZOH of the linear part to z, placed by
Ackermann on the error system of eq. 7 (:func:`design_ilo`: one encoder, learning on one channel;
:func:`design_ilo2`: both encoders, learning on the link-side and the matched channels). The gains are
:class:`IloGains`; :func:`spectral_radius` is the error system's, the observer's stability.
"""

from __future__ import annotations

import threading
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexrt.control.linear import zoh
from flexrt.model.plant import Coefficients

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
    K = _ackermann(F, H, np.exp(np.asarray(poles_s, dtype=complex) * T))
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


ALIASED = 0.1  # |sin((n + 1) theta)| below this: a mode of angle theta per period is nearly aliased after n + 1
GAP_GAIN_LIMIT = 2.0  # a gap's gain at most this many times the regular one's (:func:`gain_size`): beyond, a kick


def gap_gains(c: Coefficients, T: float, g: IloGains, gaps: int) -> tuple[IloGains, ...]:
    """The observer's gains for the first sample after a gap: entry n for n coasted periods before it (entry 0 is
    ``g``), n = 0 .. ``gaps``.

    Over n coasted periods the error system of :func:`error_system` (reduced to its states that matter: the estimate
    errors and the learned channels, F and H) runs open loop; the sample after them corrects with a gain K_n, so the
    gap and its correction map the error by (F - K_n H) F^n. With the nominal gain K that map's spectral radius
    exceeds 1 after a few periods (the correction was made for a one-period prediction error), and a run of gaps
    on a busy bus walks the estimate away. K_n places the map's poles at the nominal poles to the power n + 1: the
    error decays across a gap as over n + 1 regular samples. Since eig((F - K_n H) F^n) = eig(F^{n+1} - K_n H F^n),
    K_n is the observer gain of the pair (F^{n+1}, H F^n): Ackermann with one encoder, scipy's robust placement with
    two. Where (n + 1) periods nearly alias an oscillatory mode of F (the joint's resonance: (n + 1) theta within
    ``ALIASED`` of a multiple of pi, the pathological sampling of that pair) the mode is barely observable across
    the gap, the placement needs a gain that turns the model's error into a kick, and the regular gains are kept
    (design A: n = 12 at 1 kHz); so they are where the placement fails (two encoders, gaps of ~200 periods and
    more: F^n has lost the modes the pair must see), and where the placed gain is more than :data:`GAP_GAIN_LIMIT`
    times the regular one in :func:`gain_size`. That last rule catches the gap lengths beside an aliased one, whose
    sine is above ``ALIASED`` but whose placement still needs a gain 10-100 times the regular (design A at n = 24,
    26, 50, 52: an innovation of 85 mrad after 51 coasted periods moved the angle estimate by 5 rad). Defined where
    learning is on whole channels (``mu1`` diagonal, of 0 and 1, as every design has); other raw gains keep ``g``
    after every gap.
    """
    d = np.diag(g.mu1)
    if not (np.array_equal(g.mu1, np.diag(d)) and np.all((d == 0.0) | (d == 1.0))):
        return (g,) * (gaps + 1)
    Phi, Gam = zoh(linear_part(c), np.eye(4), T)
    E = np.eye(4)[:, d == 1.0]
    n_l, m = E.shape[1], g.outputs
    F = np.zeros((4 + n_l, 4 + n_l))
    F[:4, :4] = Phi
    F[:4, 4:] = Gam @ E
    F[4:, 4:] = np.eye(n_l)
    H = np.zeros((m, 4 + n_l))
    H[:, :4] = C_ROW if m == 1 else C_TWO
    K0, weights = error_gain(c, T, g)
    z = np.linalg.eigvals(F - K0 @ H)
    largest = GAP_GAIN_LIMIT * gain_size(K0, weights)
    angles = [abs(np.angle(v)) for v in np.linalg.eigvals(F) if abs(v.imag) > 1e-9]  # F's oscillatory modes
    out = [g]
    for n in range(1, gaps + 1):
        if any(abs(np.sin((n + 1) * a)) < ALIASED for a in angles):  # the pair nearly loses that mode
            out.append(g)
            continue
        zt = z ** (n + 1)
        A, Hn = np.linalg.matrix_power(F, n + 1), H @ np.linalg.matrix_power(F, n)
        try:
            K = _placed(A, Hn, zt, m)
        except (ValueError, np.linalg.LinAlgError):  # numerically unobservable over so long a gap: as aliased
            out.append(g)
            continue
        if gain_size(K, weights) > largest:  # beside an aliased length: the placement's gain is a kick
            out.append(g)
            continue
        mu2_n = E @ K[4:, :]
        L_n = np.linalg.solve(Gam, K[:4, :]) - mu2_n
        out.append(IloGains(L_n.reshape(g.L.shape), g.mu1.copy(), mu2_n.reshape(g.mu2.shape)))
    return tuple(out)


def error_gain(c: Coefficients, T: float, g: IloGains) -> tuple[np.ndarray, np.ndarray]:
    """The error system's gain of the observer gains ``g`` (learning on whole channels): rows for the estimate
    (Gam (L + mu2)) and the learned channels (mu2's), and the row weights of :func:`gain_size`."""
    _, Gam = zoh(linear_part(c), np.eye(4), T)
    d = np.diag(g.mu1) == 1.0
    L, mu2 = g.L.reshape(4, g.outputs), g.mu2.reshape(4, g.outputs)
    w = np.array([1.0, T, 1.0, T])
    return np.vstack([Gam @ (L + mu2), np.eye(4)[:, d].T @ mu2]), np.concatenate([w, T * w[d]])


def gain_size(K: np.ndarray, weights: np.ndarray) -> float:
    """How far a correction with the error system's gain ``K`` moves the estimate per radian of innovation: the
    Frobenius norm of K with each row weighted as what it moves within one period (angles 1, rates T, a learned
    channel T times its state's weight: ``weights``)."""
    return float(np.linalg.norm(weights[:, None] * K))


def _placed(A: np.ndarray, H: np.ndarray, z: np.ndarray, outputs: int) -> np.ndarray:
    """The gain K with eig(A - K H) = z: Ackermann for one output, scipy's robust placement for two."""
    if outputs == 1:
        return _ackermann(A, H, z)
    from scipy.signal import place_poles

    with warnings.catch_warnings():  # as in place_ilo2: the poles are exact when it stops short
        warnings.simplefilter("ignore", UserWarning)
        return place_poles(A.T, H.T, _conjugate_exact(z), method="YT", maxiter=20).gain_matrix.T


def _ackermann(F: np.ndarray, H: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The observer gain K (n x 1) with eig(F - K H) = z, for one output row H (Ackermann: phi(F) O^-1 e_n)."""
    n = F.shape[0]
    coeffs = np.real(np.poly(z))  # desired characteristic polynomial
    obs = np.vstack([H @ np.linalg.matrix_power(F, i) for i in range(n)])
    phiF = _polyval_matrix(coeffs, F)
    en = np.zeros((n, 1))
    en[n - 1, 0] = 1.0
    return phiF @ np.linalg.solve(obs, en)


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
