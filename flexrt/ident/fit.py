"""Fit of the flexible-joint model (:mod:`flexrt.model.plant`) to a recorded excitation: linear-in-parameters least
squares on filtered signals, with jackknife confidence.

Both equations of the model are linear in theta = (I, J, K, MgL, a1, a2) once the friction shape (c1, c2, c3, from
the nominal model) is fixed:

    link:   0     = I q1'' + K (q1 - q2) + MgL sin q1
    motor:  tau_u = J q2'' + K (q2 - q1) + a1 tanh(c1 q2') + a2 [tanh(c2 q2') - tanh(c3 q2')] - tau_d(t)

The unknown load torque tau_d on the motor is modelled as slow (cubic splines, a knot every :data:`NUISANCE_KNOTS` s),
its coefficients fitted with theta and dropped. Every column and the torque go through the same causal 4th-order
Butterworth low-pass (the equations stay exact under a linear filter); the accelerations are central second
differences of the filtered angles, the friction columns use the motor rate of the zero-phase-smoothed angle. The
torque acting over a period is the command of ``delay`` periods before (the drive latches it on the next SYNC):
the delay in whole periods that leaves the smallest residual is taken. The fit goes in two stages (:func:`_solve`):
the link equation alone gives I/K and MgL/K, then the motor equation and the rigid-body sum of both, stacked and
each weighted by its residual's rms, give K, J and the friction. Several runs stack their rows, each with its own
load-torque splines. Standard deviations: delete-one-block jackknife over :data:`BLOCKS` contiguous blocks, which
holds for the correlated residuals of filtered data where the textbook formula would flatter. It measured within
0.3 % of the truth offline; on the bench the noise of the drive's sampling instants dominates (README).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import interpolate, signal

from flexrt.model.plant import PlantParams

PARAMS = ("I", "J", "K", "MgL", "a1", "a2")
UNITS = {"I": "kg m^2", "J": "kg m^2", "K": "N m/rad", "MgL": "N m", "a1": "N m", "a2": "N m"}
CUTOFF_HZ = 40.0  # the low-pass on both sides: above the band; near the joint's resonance (35-50 Hz), which a
# lower cutoff biases (25 Hz: -6 % on a stiff joint offline) and a higher lets in the noise of the bench's sampling
# instants (60 Hz: twice the jackknife std)
NUISANCE_KNOTS = 1.0  # [s] between the knots of the unknown load torque's splines (it may vary up to ~0.25 Hz)
BLOCKS = 8  # jackknife blocks
SKIP = 0.3  # [s] dropped at the start of a window (the filter's transient)
DELAYS = (0, 1, 2)  # torque delays tried [periods]


@dataclass
class Data:
    """One record at ``rate_hz``: link angle ``y`` [rad], motor angle ``qm`` [rad] and the torque the drive applied
    for each sample's command ``u`` [N m] (command k acts from the drive's next latch), all of one length."""

    rate_hz: float
    y: np.ndarray
    qm: np.ndarray
    u: np.ndarray
    use: np.ndarray | None = None  # rows the fit may use (None: all); False near a missing sample



@dataclass
class Estimate:
    values: dict[str, float]
    std: dict[str, float]
    delay: int
    residual_rms: tuple[float, float]  # link [N m], motor [N m] equation
    condition: float  # of the column-scaled design matrix
    nuisance: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def relative_std(self, name: str) -> float:
        v = self.values[name]
        return self.std[name] / abs(v) if v != 0.0 else math.inf


def lowpass(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """The causal filter applied to every column (along axis 0)."""
    b, a = signal.butter(4, CUTOFF_HZ, fs=rate_hz)
    return signal.lfilter(b, a, x, axis=0)


def motor_rate(qm: np.ndarray, rate_hz: float) -> np.ndarray:
    """q2' [rad/s] of the zero-phase-smoothed motor angle (for the friction columns: a nonlinear function of the rate
    needs the rate, not its filtered version)."""
    b, a = signal.butter(2, CUTOFF_HZ, fs=rate_hz)
    return np.gradient(signal.filtfilt(b, a, qm), 1.0 / rate_hz)


def friction_columns(w: np.ndarray, nominal: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """The columns of a1 and a2 (the resistive friction is -a1 col1 - a2 col2, as in plant.friction)."""
    return np.tanh(nominal.c1 * w), np.tanh(nominal.c2 * w) - np.tanh(nominal.c3 * w)


def nuisance_basis(n: int, rate_hz: float) -> np.ndarray:
    """Columns of a slow torque over n samples: cubic B-splines on knots every NUISANCE_KNOTS s (they hold a sine of
    up to ~0.25 Hz to a fraction of a percent, where a few Fourier lines leak)."""
    t = np.arange(n) / rate_hz
    span = max(t[-1], 1e-9)
    inner = np.linspace(0.0, span, max(2, math.ceil(span / NUISANCE_KNOTS) + 1))
    knots = np.concatenate([[inner[0]] * 3, inner, [inner[-1]] * 3])
    return interpolate.BSpline.design_matrix(np.clip(t, 0.0, span), knots, 3).toarray()


def applied_torque(u: np.ndarray, delay: int) -> np.ndarray:
    """The torque acting around each sample: the mean of the two ZOH periods the central difference spans."""
    held = np.concatenate([np.full(delay, u[0]), u[: u.size - delay]]) if delay else u.copy()
    prev = np.concatenate([held[:1], held[:-1]])
    return 0.5 * (held + prev)


def design(data: Data, nominal: PlantParams, delay: int) -> dict[str, np.ndarray]:
    """The filtered columns of both equations (``keep``: the rows used)."""
    fs = data.rate_hz
    n = data.y.size
    f1, f2 = friction_columns(motor_rate(data.qm, fs), nominal)
    raw = np.column_stack([data.y, data.qm, np.sin(data.y), f1, f2, applied_torque(data.u, delay),
                           nuisance_basis(n, fs)])
    flt = lowpass(raw, fs)
    keep = np.zeros(n, dtype=bool)
    keep[min(n - 1, round(SKIP * fs)): n - 1] = True
    if data.use is not None:
        keep &= data.use
    return {"d2y": _d2(flt[:, 0], fs), "d2q": _d2(flt[:, 1], fs), "defl": flt[:, 0] - flt[:, 1], "sin": flt[:, 2],
            "f1": flt[:, 3], "f2": flt[:, 4], "u": flt[:, 5], "nuisance": flt[:, 6:], "keep": keep}


def design_pieces(pieces: list[Data], nominal: PlantParams, delay: int) -> dict[str, np.ndarray]:
    """The columns of several records (runs) stacked, each with its own load-torque splines (block diagonal)."""
    parts = [design(d, nominal, delay) for d in pieces]
    if len(parts) == 1:
        return parts[0]
    out = {k: np.concatenate([c[k] for c in parts]) for k in parts[0] if k != "nuisance"}
    widths = [c["nuisance"].shape[1] for c in parts]
    nb = np.zeros((sum(c["nuisance"].shape[0] for c in parts), sum(widths)))
    row = col = 0
    for c, w in zip(parts, widths, strict=True):
        nb[row:row + c["nuisance"].shape[0], col:col + w] = c["nuisance"]
        row, col = row + c["nuisance"].shape[0], col + w
    out["nuisance"] = nb
    return out


def _d2(x: np.ndarray, fs: float) -> np.ndarray:
    return np.concatenate([[0.0], (x[2:] - 2.0 * x[1:-1] + x[:-2]) * fs * fs, [0.0]])


def _lstsq(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """Least squares by the normal equations of the column-scaled matrix (a few tens of columns, well conditioned
    once scaled: the condition number is returned and checked); with that condition number."""
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0.0] = 1.0
    an = a / scale
    gram = an.T @ an
    ev = np.linalg.eigvalsh(gram)
    cond = math.sqrt(ev[-1] / ev[0]) if ev[0] > 0 else math.inf
    theta = np.linalg.lstsq(gram, an.T @ b, rcond=None)[0]
    return theta / scale, cond


def _solve(c: dict[str, np.ndarray], rows: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
    """theta (PARAMS, then the nuisance coefficients), the condition number, the two residuals' rms.

    Stage 1, the link equation alone, as the deflection it predicts: (q1 - q2) = -(I/K) q1'' - (MgL/K) sin q1
    (the equation is homogeneous: stacked with the motor equation, its residual would pull I, K and MgL towards 0
    together). Stage 2, the motor equation with I = r1 K, MgL = r2 K substituted into the rigid-body sum of both
    (tau_u = I q1'' + J q2'' + MgL sin q1 + friction - tau_d), which sets K by the whole arm's inertia too."""
    link = np.column_stack([-c["d2y"][rows], -c["sin"][rows]])
    r, cond1 = _lstsq(link, c["defl"][rows])
    res_link = c["defl"][rows] - link @ r
    shared = np.column_stack([c["d2q"][rows], c["f1"][rows], c["f2"][rows], -c["nuisance"][rows]])  # J, a1, a2, d
    a_m = np.column_stack([-c["defl"][rows], shared])  # K (q2 - q1) + J q2'' + friction - tau_d
    a_r = np.column_stack([r[0] * c["d2y"][rows] + r[1] * c["sin"][rows], shared])  # K (r1 q1'' + r2 sin q1) + ...
    u = c["u"][rows]
    theta2, _ = _lstsq(np.vstack([a_m, a_r]), np.concatenate([u, u]))
    w_m = max(float(np.sqrt(np.mean((u - a_m @ theta2) ** 2))), 1e-12)
    w_r = max(float(np.sqrt(np.mean((u - a_r @ theta2) ** 2))), 1e-12)
    theta2, cond2 = _lstsq(np.vstack([a_m / w_m, a_r / w_r]), np.concatenate([u / w_m, u / w_r]))
    k, j = theta2[0], theta2[1]
    theta = np.concatenate([[r[0] * k, j, k, r[1] * k], theta2[2:]])
    return theta, max(cond1, cond2), (float(np.sqrt(np.mean(res_link**2))) * abs(k),
                                      float(np.sqrt(np.mean((u - a_m @ theta2) ** 2))))


def least_squares(data: Data | list[Data], nominal: PlantParams) -> Estimate:
    """The estimate from one record or several (the runs of one identification), with its jackknife standard
    deviations; the torque delay chosen by the motor residual."""
    pieces = data if isinstance(data, list) else [data]
    best: tuple[float, int, dict, tuple] | None = None
    for delay in DELAYS:
        c = design_pieces(pieces, nominal, delay)
        out = _solve(c, c["keep"])
        if best is None or out[2][1] < best[0]:
            best = (out[2][1], delay, c, out)
    assert best is not None
    _, delay, c, (theta, cond, residuals) = best
    keep = c["keep"]
    jack = []
    for p in np.array_split(np.flatnonzero(keep), BLOCKS):
        rows = keep.copy()
        rows[p] = False
        jack.append(_solve(c, rows)[0][: len(PARAMS)])
    jack_a = np.array(jack)
    std = np.sqrt((BLOCKS - 1) / BLOCKS * np.sum((jack_a - jack_a.mean(axis=0)) ** 2, axis=0))
    values = {k: float(v) for k, v in zip(PARAMS, theta[: len(PARAMS)], strict=True)}
    return Estimate(values, {k: float(s) for k, s in zip(PARAMS, std, strict=True)}, delay, residuals, cond,
                    theta[len(PARAMS):])
