"""Tracking, effort, chatter and estimation metrics over a time window (SI units).

metrics.json keys per controller: ``rms_e1``, ``max_e1`` [rad] (e1 = q1 - r), ``rms_tau`` [N m] and ``tv_tau``
[N m/s] of the command, ``rms_err_x2`` [rad/s], ``rms_err_x3`` [rad], ``rms_err_x4`` [rad/s] (true minus
estimate) and ``rms_err_lumped_d`` [rad/s^2], each over the samples with window[0] <= t <= window[1]; given the
drive's clamp, ``unstable`` (diverged included) and ``unstable_reason`` (null when stable) of
:mod:`flexrt.sim.instability`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexrt.sim.closed_loop import Trace
from flexrt.sim.instability import judge


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


def total_variation_rate(u: np.ndarray, duration: float) -> float:
    """Total variation of the torque per second [N m/s] (chattering)."""
    return float(np.sum(np.abs(np.diff(u))) / duration) if u.size > 1 and duration > 0 else math.nan


def trace_metrics(tr: Trace, window: tuple[float, float], clamp: float | None = None) -> dict[str, Any]:
    """The metrics.json entry of one controller. NaN (null in JSON) where the run diverged before the window.
    ``clamp``: the drive's torque clamp [N m] (:func:`~flexrt.sim.instability.drive_clamp`); given, the entry
    holds the run's ``unstable`` verdict and its reason."""
    t = tr["t"]
    m = (t >= window[0]) & (t <= window[1])
    out: dict[str, Any] = {"kind": tr.kind, "diverged": tr.diverged, "diverged_at": tr.diverged_at}
    if clamp is not None:
        verdict = judge(tr["q1"] - tr["r"], tr["u"], t, window, clamp, tr.diverged)
        out.update(unstable=bool(verdict.unstable[0]), unstable_reason=verdict.reason(0))
    if tr.diverged or not m.any():
        for key in ("rms_e1", "max_e1", "rms_tau", "tv_tau", "rms_err_x2", "rms_err_x3", "rms_err_x4",
                    "rms_err_lumped_d"):
            out[key] = None
        return out
    e1 = tr["q1"][m] - tr["r"][m]
    u = tr["u"][m]
    span = float(t[m][-1] - t[m][0]) if m.sum() > 1 else 0.0
    out.update(
        rms_e1=_rms(e1),
        max_e1=float(np.max(np.abs(e1))),
        rms_tau=_rms(u),
        tv_tau=total_variation_rate(u, span),
        rms_err_x2=_rms(tr["dq1"][m] - tr["xh2"][m]),
        rms_err_x3=_rms(tr["q2"][m] - tr["xh3"][m]),
        rms_err_x4=_rms(tr["dq2"][m] - tr["xh4"][m]),
        rms_err_lumped_d=_rms(tr["d_lumped"][m] - tr["d_lumped_hat"][m]),
    )
    return out


def batch_rms_e1(e1: np.ndarray, t: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    """RMS e1 per plant over the window; NaN for diverged plants."""
    m = (t >= window[0]) & (t <= window[1])
    return np.sqrt(np.mean(e1[m] ** 2, axis=0))
