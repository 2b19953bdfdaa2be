"""An identification run's records (``records.npz`` of the master's loop) as uniform per-sample signals.

Control sample k sits at t_k = k T. A period the loop skipped (an overrun) has no row: the drive held the last
command, and both angles are missing. A missed sample has its row with NaN angles. Missing angles are interpolated
linearly and their neighbourhood is kept out of the fit (:attr:`Excitation.gap`). A sample latched late (its SYNC
left after its deadline, ``wake_lateness_us``) is moved back onto the k T grid along the local rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexrt.config import RunConfig
from flexrt.ident.fit import Data
from flexrt.model.build import drive_scaling
from flexrt.ops import ARRAY

GAP_GUARD = 5  # samples kept out of the fit on each side of a missing angle


@dataclass
class Excitation:
    """The excitation part of a run: ``data`` (torque as the drive applied it), ``gap`` (samples near a missing
    angle), ``t0`` its first sample's control time [s], ``saturated`` (samples at the drive's torque limit)."""

    data: Data
    gap: np.ndarray
    t0: float
    saturated: np.ndarray
    missing: int


def load_run(path: Path, cfg: RunConfig, start: int, stop: int) -> Excitation:
    """Samples ``start`` <= k < ``stop`` of ``path`` (records.npz), cut at the last control sample with both
    angles (the samples missed before a stop are no data)."""
    with np.load(path) as r:
        k, y, qm, u = r["k"], r["y"], r["q1"], r["u"]
        late = r["wake_lateness_us"] * 1e-6 if "wake_lateness_us" in r.files else np.zeros(k.size)
    ctl = k >= 0
    k, y, qm, u, late = k[ctl].astype(np.int64), y[ctl], qm[ctl], u[ctl], late[ctl]
    good = np.flatnonzero(np.isfinite(y) & np.isfinite(qm))
    n = int(k[good[-1]]) + 1 if good.size else 0  # up to the last sample with both angles (a run cut by misses)
    keep = k < n
    k, y, qm, u, late = k[keep], y[keep], qm[keep], u[keep], late[keep]
    stop = min(stop, n)
    yy, qq, uu, dt = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), np.zeros(n)
    yy[k], qq[k], uu[k] = y, qm, u
    dt[k] = np.where(np.isfinite(late), late, 0.0)
    missing = ~(np.isfinite(yy) & np.isfinite(qq))
    yy, qq = _on_grid(_fill(yy), dt, cfg.rate_hz), _on_grid(_fill(qq), dt, cfg.rate_hz)
    uu = _hold(uu)
    scaling = drive_scaling(cfg)
    applied = np.asarray(scaling.quantise_torque(uu, ARRAY), dtype=float)
    sl = slice(start, max(start, stop))
    gap = (np.convolve(missing.astype(float), np.ones(2 * GAP_GUARD + 1), mode="same") > 0 if missing.size
           else np.zeros(0, dtype=bool))  # a run stopped before control: no samples at all
    data = Data(cfg.rate_hz, yy[sl], qq[sl], applied[sl])
    saturated = np.abs(applied[sl]) >= scaling.max_torque * (1.0 - 1e-9)
    return Excitation(data, gap[sl], start * cfg.period, saturated, int(missing[sl].sum()))


def _on_grid(x: np.ndarray, late: np.ndarray, rate_hz: float) -> np.ndarray:
    """Angles latched ``late`` [s] after t_k (the SYNC left that late: the drive samples on its arrival), moved back
    to t_k along the local rate. A VM stall of 0.5 ms at 2 rad/s is 1 mrad, 20 counts, and a second difference of
    1000 rad/s^2: a handful of them made most of the fit's noise on the bench."""
    if x.size < 3 or not late.any():
        return x
    return x - late * np.gradient(x, 1.0 / rate_hz)


def _hold(x: np.ndarray) -> np.ndarray:
    """NaN -> the last finite value before (a skipped period: the drive held its command); 0 before the first."""
    idx = np.where(np.isfinite(x), np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = x[idx]
    return np.where(np.isfinite(out), out, 0.0)


def _fill(x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    if ok.all() or not ok.any():
        return np.where(ok, x, 0.0)
    i = np.arange(x.size)
    return np.interp(i, i[ok], x[ok])
