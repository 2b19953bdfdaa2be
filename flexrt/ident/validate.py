"""Validation of an estimate on held-out data: what the identified model predicts against what was measured.

Two predictions, each free of the unknown load torque where it can be:

* **joint deflection** q1 - q2: the link's equation simulated (RK4) from the measured motor angle over the
  held-out window in 1 s pieces, each from the link angle and rate at its start that fit it best (two numbers a
  piece; the link's oscillation is undamped, so one disturbed sample would otherwise ring to the window's end).
  No unknown input acts on the link, so this is a pure simulation of I, K and MgL;
* **motor torque**: the torque the motor equation needs for the measured motion, J q2'' + K (q2 - q1) + friction,
  against the torque applied (both through the fit's filter). The slow load torque, unknown on new data, is fitted
  on the window itself (its splines alone; everything else is held at the estimate).

The fit figure is 100 (1 - |measured - predicted| / |measured - mean|) [%] (100: perfect).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from flexrt.ident.fit import CUTOFF_HZ, Data, Estimate, design
from flexrt.model.plant import PlantParams


@dataclass
class Validation:
    t: np.ndarray  # [s] from the window's start
    deflection: tuple[np.ndarray, np.ndarray]  # measured, predicted [rad]
    torque: tuple[np.ndarray, np.ndarray]  # applied, predicted [N m] (filtered), at t_torque
    t_torque: np.ndarray  # [s] the rows the torque is compared on (past the filter's start)
    fit_deflection: float  # [%]
    fit_torque: float  # [%]


def fit_percent(measured: np.ndarray, predicted: np.ndarray) -> float:
    spread = float(np.linalg.norm(measured - np.mean(measured)))
    return 100.0 * (1.0 - float(np.linalg.norm(measured - predicted)) / spread) if spread > 0 else float("nan")


SEGMENT = 1.0  # [s] the deflection is simulated in pieces this long, each from its own fitted initial state


def simulate_link(est: Estimate, data: Data) -> np.ndarray:
    """The link angle [rad] the estimate predicts from the measured motor angle (linear between samples), in
    :data:`SEGMENT` s pieces, each from the initial link angle and rate that fit it best (one Gauss-Newton step from
    the smoothed measurement: the response is linear in them to within the sine's curvature). The link's
    oscillation is undamped: one long simulation would carry a single disturbed sample's error to its end."""
    fs = data.rate_hz
    b, a = signal.butter(2, CUTOFF_HZ, fs=fs)
    ys = signal.filtfilt(b, a, data.y) if data.y.size > 12 else data.y
    n = max(2, round(SEGMENT * fs))
    out = np.empty(data.y.size)
    for s0 in range(0, data.y.size, n):
        sl = slice(s0, min(data.y.size, s0 + n))
        out[sl] = _fitted_piece(est, data.y[sl], ys[sl], data.qm[sl], fs)
    return out


def _fitted_piece(est: Estimate, y: np.ndarray, ys: np.ndarray, qm: np.ndarray, fs: float) -> np.ndarray:
    x0 = np.array([float(ys[0]), float((ys[1] - ys[0]) * fs) if ys.size > 1 else 0.0])
    base = _link(est, qm, fs, x0[0], x0[1])
    if y.size < 3:
        return base
    steps = (1e-4, 1e-2)  # [rad], [rad/s]
    jac = np.column_stack([(_link(est, qm, fs, x0[0] + steps[0], x0[1]) - base) / steps[0],
                           (_link(est, qm, fs, x0[0], x0[1] + steps[1]) - base) / steps[1]])
    dx = np.linalg.lstsq(jac, y - base, rcond=None)[0]
    return _link(est, qm, fs, *(x0 + dx))


def _link(est: Estimate, qm: np.ndarray, fs: float, q: float, w: float) -> np.ndarray:
    v = est.values
    inv_i, k, mgl = 1.0 / v["I"], v["K"], v["MgL"]
    h = 1.0 / fs
    out = np.empty(qm.size)

    def acc(q1: float, q2: float) -> float:
        return (-k * (q1 - q2) - mgl * np.sin(q1)) * inv_i

    for j in range(qm.size):
        out[j] = q
        q2a = qm[j]
        q2b = qm[j + 1] if j + 1 < qm.size else qm[j]
        q2m = 0.5 * (q2a + q2b)
        k1q, k1w = w, acc(q, q2a)
        k2q, k2w = w + 0.5 * h * k1w, acc(q + 0.5 * h * k1q, q2m)
        k3q, k3w = w + 0.5 * h * k2w, acc(q + 0.5 * h * k2q, q2m)
        k4q, k4w = w + h * k3w, acc(q + h * k3q, q2b)
        q += h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        w += h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
    return out


def validate(est: Estimate, data: Data, nominal: PlantParams) -> Validation:
    """Both predictions of ``est`` on ``data`` (the held-out window); see the module docstring."""
    link = simulate_link(est, data)
    defl_meas, defl_pred = data.y - data.qm, link - data.qm
    c = design(data, nominal, est.delay)
    keep = c["keep"]
    v = est.values
    need = v["J"] * c["d2q"] - v["K"] * c["defl"] + v["a1"] * c["f1"] + v["a2"] * c["f2"]
    nb = -c["nuisance"][keep]
    coef, *_ = np.linalg.lstsq(nb, (c["u"] - need)[keep], rcond=None)
    pred = need[keep] + nb @ coef
    meas = c["u"][keep]
    t = np.arange(data.y.size) / data.rate_hz
    return Validation(t, (defl_meas, defl_pred), (meas, pred), t[keep], fit_percent(defl_meas, defl_pred),
                      fit_percent(meas, pred))
