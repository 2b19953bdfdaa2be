"""Each SYNC stamp of a bench run against the drive's true latch instant (measurement only: the controller never
sees the truth).

The emulated drive records, per SYNC, the instant it latched its encoders (``plant.npz`` ``wall``: the SYNC's
receive stamp moved onto its ``time.monotonic``, plus any ``emulator.latch_delay``); the controller records, per
cycle, its SYNC stamps on its own ``time.monotonic`` (``records.npz`` ``sync_before``, ``sync_after``,
``sync_echo``). Both processes run on one host, so the clocks are the same and the stamps compare directly. Row i
of the records sent the i-th SYNC (one per cycle), which the drive records as ``sync = i + 1``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexrt.config import load_config

SOURCES = ("sync_before", "sync_after", "sync_echo")


def latch_per_row(run: Path, rows: int) -> np.ndarray:
    """The drive's true latch instant [s, monotonic] of the SYNC each of the ``rows`` record rows of run folder
    ``run`` sent (NaN where the drive recorded none)."""
    with np.load(run / "plant.npz") as p:
        sync, wall = p["sync"], p["wall"]
    truth = np.full(rows, np.nan)
    i = sync - 1  # row i sent SYNC i + 1
    ok = (i >= 0) & (i < rows)
    truth[i[ok]] = wall[ok]
    return truth


def stamp_errors(run: Path) -> dict[str, dict[str, float]]:
    """Per source of run folder ``run``: mean, std, p99 of stamp - true latch [us] over the control rows, the std
    of the offset error delta_stamp - delta_true [us] (what the observer sees: the grid origin's error included),
    the interquartile spread (:func:`_spread`) and the count; ``true_offset``: the true delta_k [us] itself;
    ``told`` (a stamped run): the offsets the step was told minus the true ones [us], whichever source gave them."""
    with np.load(run / "records.npz") as r:
        k = r["k"]
        stamps = {s: r[s] for s in SOURCES if s in r.files}
        told = r["sample_offset_us"] if "sample_offset_us" in r.files else None
    truth = latch_per_row(run, len(k))
    ctl = np.flatnonzero(k >= 0)
    out: dict[str, dict[str, float]] = {}
    if not ctl.size:
        return out
    i0 = ctl[0]
    for name, s in stamps.items():
        err = (s - truth)[ctl] * 1e6
        good = np.isfinite(err)
        if not good.any():
            continue
        e = err[good]
        offset_err = err[good] - (s[i0] - truth[i0]) * 1e6  # delta_stamp - delta_true: origin's error included
        out[name] = {**_spread(e), "offset_std": float(np.nanstd(offset_err)), "n": int(good.sum())}
    true_off = (truth[ctl] - truth[i0] - (k[ctl] - k[i0]) * load_period(run)) * 1e6
    f = np.isfinite(true_off)
    out["true_offset"] = {**_spread(true_off[f]), "offset_std": float("nan"), "n": int(f.sum())}
    if told is not None and load_config(run / "config.yaml").sensing.timestamps != "none":
        e = told[ctl] - true_off  # the offsets the step was told, whatever their source
        g = np.isfinite(e)
        if g.any():
            out["told"] = {**_spread(e[g]), "offset_std": float(e[g].std()), "n": int(g.sum())}
    return out


def _spread(e: np.ndarray) -> dict[str, float]:
    """mean, std, p99, and the std a normal distribution with the same interquartile range has ("iqr_std": the
    spread without the host's rare stalls, which dominate the std on a loaded VM) [us]."""
    p25, p75, p99 = np.percentile(e, [25, 75, 99])
    return {"mean": float(e.mean()), "std": float(e.std()), "p99": float(p99), "iqr_std": float((p75 - p25) / 1.349)}


def load_period(run: Path) -> float:
    """The control period [s] of run folder ``run`` (its resolved config)."""
    return load_config(run / "config.yaml").period
