"""The ``unstable`` verdict of a run: a loop that stays bounded but does not settle (issue 16, item 3).

``diverged`` (:mod:`flexrt.control.divergence`) only catches states beyond the config's sane bounds. A loop whose
linearisation is unstable often never gets there: the drive's torque clamp (0x6072) turns the growing mode into a
bounded limit cycle (design E on the P15 plant with a 1.3x torque gain: ~23 Hz, the torque at the clamp half of
the time, e1 ~50 mrad RMS; design A there: ~3.6 rad RMS), which every figure built on ``diverged`` counted stable.

The verdict is judged from the run's own samples over the judged span: the metrics window, or the last half of
the run when the window holds fewer than :data:`MIN_SAMPLES` of its samples. The span is cut into four equal
segments; "first" and "last" below are the first and the last of them. A run is unstable when it diverged
(or any e1 or u of the span is not finite) or when any one clause holds:

- ``clamp``: the torque command is at the drive's clamp (|u| >= (1 - 1e-6) u_max) on more than
  :data:`CLAMP_SHARE` of the span's samples;
- ``oscillation``: the oscillatory part of e1 (e1 minus its centred moving mean over :data:`OSC_SPAN` s, which
  keeps components above ~5 Hz and removes the reference's slow tracking error) has an RMS above
  :data:`OSC_FLOOR` in the last segment and has not decayed: at least :data:`OSC_DECAY` times its RMS in the
  first segment;
- ``growth``: that oscillatory RMS grew more than :data:`GROWTH` times from the first segment to the last, and
  is above :data:`GROWTH_FLOOR` there: a mode still growing below the clamp and the oscillation floor. Judged on
  the oscillatory part, not on e1 itself: the reference's slow tracking error moves through its phase across
  the segments, and in a short window (2 s of a 1 rad/s sine) its segment RMS varies
  tenfold in a stable run (design E, 3 s).

Thresholds, from measurement. Stable today:
each controller of each ``config/*.yaml`` by ``flexrt sim`` (paper.yaml's two and tune-from-paper.yaml's diverge), the
200 Monte Carlo plants of config/default.yaml at +/-15 % (seed 1) and the 17 trial plants of each controller of
default.yaml and the two-encoder 500 Hz / 2 kHz configs. Unstable: designs A and E of those three configs on the
P15 and the nominal plant seen with a torque gain g of 1.0-2.0 (I, J, K, MgL divided by g) wherever their
linearised loop at that plant has a radius above 1 (down to 1.0003). Largest over the stable / smallest over the
unstable: torque share at the clamp 0.027 (the 500 Hz sliding mode's sign switching on two corners) / 0.073;
oscillatory RMS 5.2 mrad (the same) / 23.5 mrad, its last / first ratio >= 0.88 in every limit cycle (a decaying
one at radius 0.99995: 0.71); of the stable runs whose oscillatory RMS exceeds 1 mrad none grew more than
1.85x between the segments. So :data:`CLAMP_SHARE` 4.5 % and :data:`OSC_FLOOR` 11 mrad sit at the geometric
mean of the two sides (a factor 1.7 and 2.1 from each), :data:`OSC_DECAY` 0.8 between 0.71 and 0.88 (0.8 over the
6 s between the segments is a time constant of ~27 s: no decay to speak of); every unstable case meets both the
clamp and the oscillation clause. The limit cycles seen saturate within a second, so no case needed the growth
clause, which is for a mode growing slowly below the clamp: :data:`GROWTH` 3 (1.6x the stable runs' 1.85) above
:data:`GROWTH_FLOOR` 1 mrad (20 link-encoder counts of 2^17; below it a ratio is one of quantisation noise). The sliding
mode's linearisation leaves out its switching term, so its radius is no verdict: on P15 at g 1.1-1.7 it is
1.003-1.034 while the runs track at 25 mrad RMS, and the criterion rightly leaves them stable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexrt.config import RunConfig
from flexrt.model.build import drive_scaling

CLAMP_SHARE = 0.045  # share of the judged samples with the torque at the clamp, at most
CLAMP_TOL = 1e-6  # |u| >= (1 - CLAMP_TOL) u_max counts as at the clamp (the quantised clamp to rounding)
OSC_SPAN = 0.1  # [s] the moving mean's span: the residual keeps ~5 Hz and above (the 18-25 Hz modes whole)
OSC_FLOOR = 0.011  # [rad] oscillatory RMS of the last segment, at most
OSC_DECAY = 0.8  # last / first segment's oscillatory RMS below this: decaying, not sustained
GROWTH = 3.0  # last / first segment's oscillatory RMS, at most
GROWTH_FLOOR = 0.001  # [rad] a growth only counts above this oscillatory RMS of the last segment
MIN_SAMPLES = 40  # the window must hold this many samples, else the run's last half is judged
SEGMENTS = 4


def drive_clamp(cfg: RunConfig) -> float:
    """The drive's torque clamp u_max [N m]: max_torque_permille / 1000 of the rated torque (0x6072, 0x6076)."""
    return drive_scaling(cfg).max_torque


@dataclass(frozen=True)
class Instability:
    """Per run (column): the verdict and the statistics it is drawn from (NaN where not judged)."""

    unstable: np.ndarray  # (N,) bool, diverged included
    diverged: np.ndarray  # (N,) bool: diverged, or a non-finite sample in the judged span
    clamp_share: np.ndarray  # (N,) share of the judged samples with the torque at the clamp
    osc_last: np.ndarray  # (N,) [rad] oscillatory RMS of e1 in the last segment
    osc_ratio: np.ndarray  # (N,) last / first segment's oscillatory RMS

    def reason(self, i: int = 0) -> str | None:
        """Why run ``i`` is unstable (None: it is not): every clause that holds, with its figure."""
        if self.diverged[i]:
            return "diverged"
        out = []
        if self.clamp_share[i] > CLAMP_SHARE:
            out.append(f"torque at the clamp {100 * self.clamp_share[i]:.0f} %")
        if _oscillating(self.osc_last[i], self.osc_ratio[i]):
            out.append(f"sustained oscillation {1e3 * self.osc_last[i]:.1f} mrad RMS")
        if _growing(self.osc_last[i], self.osc_ratio[i]):
            out.append(f"oscillation growing x{self.osc_ratio[i]:.1f} to {1e3 * self.osc_last[i]:.1f} mrad RMS")
        return "; ".join(out) or None


def _oscillating(osc_last: np.ndarray, osc_ratio: np.ndarray) -> np.ndarray:
    return (osc_last > OSC_FLOOR) & (osc_ratio >= OSC_DECAY)


def _growing(osc_last: np.ndarray, osc_ratio: np.ndarray) -> np.ndarray:
    return (osc_last > GROWTH_FLOOR) & (osc_ratio > GROWTH)


def _rms(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(v * v, axis=0))


def _ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b > 0, a / np.where(b > 0, b, 1.0), np.where(a > 0, np.inf, 1.0))


def judge(e1: np.ndarray, u: np.ndarray, t: np.ndarray, window: tuple[float, float], clamp: float,
          diverged: np.ndarray | bool = False) -> Instability:
    """The verdict of runs whose samples are ``e1`` = q1 - r [rad] and the torque command ``u`` [N m] at the
    instants ``t`` [s], each of shape (steps,) for one run or (steps, N) for N; ``clamp``: the drive's u_max
    [N m] (:func:`drive_clamp`); ``diverged``: the runs' own divergence flags (scalar or (N,))."""
    e1 = np.asarray(e1, dtype=float)
    u = np.asarray(u, dtype=float)
    if e1.ndim == 1:
        e1, u = e1[:, None], u[:, None]
    t = np.asarray(t, dtype=float)[: e1.shape[0]]
    n_runs = e1.shape[1]
    div = np.broadcast_to(np.asarray(diverged, dtype=bool), (n_runs,)).copy()
    m = (t >= window[0]) & (t <= window[1])
    if m.sum() < MIN_SAMPLES:
        m = t >= t[len(t) // 2] if t.size else m
    e, uu = e1[: t.size][m], u[: t.size][m]
    nan = np.full(n_runs, np.nan)
    half = max(int(round(OSC_SPAN / (t[1] - t[0]) / 2)), 1) if t.size > 1 else 1
    if e.shape[0] < max(MIN_SAMPLES, SEGMENTS * (2 * half + 2)):  # too short to judge: only divergence counts
        return Instability(div, div, nan, nan, nan)
    div |= ~np.all(np.isfinite(e), axis=0) | ~np.all(np.isfinite(uu), axis=0)
    e = np.where(np.isfinite(e), e, 0.0)  # a diverged run's figures are not used; keep them finite
    share = np.mean(np.abs(np.where(np.isfinite(uu), uu, 0.0)) >= (1.0 - CLAMP_TOL) * clamp, axis=0)
    c = np.cumsum(np.vstack([np.zeros((1, n_runs)), e]), axis=0)
    width = 2 * half + 1
    osc = e[half: e.shape[0] - half] - (c[width:] - c[:-width]) / width  # e1 minus its centred moving mean
    oseg = np.array_split(osc, SEGMENTS, axis=0)
    osc_first, osc_last = _rms(oseg[0]), _rms(oseg[-1])
    osc_ratio = _ratio(osc_last, osc_first)
    bad = (share > CLAMP_SHARE) | _oscillating(osc_last, osc_ratio) | _growing(osc_last, osc_ratio)
    return Instability(div | bad, div, share, osc_last, osc_ratio)
