"""Stability margins of the sampled closed loop: how far the true arm and drive may depart from the design model.

Computed on the assembled linear loop (:mod:`flexrt.sim.linearloop`), the controller as designed:

- gain margin up and down: the torque gains g (a kt error: the plant receives g x the command) between which the
  loop stays stable, found on a fine grid of g and refined by bisection; in dB, 20 log10(g);
- delay margin: the largest true transport delay [periods, fractional] up to which the loop stays stable, from
  the designed delay upwards;
- the least-damped closed-loop mode: each eigenvalue z of the loop matrix as s = ln(z) / T, its frequency |Im s|
  / 2 pi and damping ratio -Re(s) / |s| (a pure delay's z = 0 has none);
- the input sensitivity peak Ms = max |S| with S = 1 / (1 + L) and L the loop broken at the torque command (the
  loop matrix is M0 + g b c^T, so L(z) = -c^T (zI - M0)^-1 b), and the symmetric disk margin
  alpha = 2 / max |(1 - L) / (1 + L)| with the gain range [(2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha)]
  and the phase +/- 2 atan(alpha / 2) it guarantees at once (Seiler, Packard and Gahinet 2020).

A loop that is unstable as designed has no margins: its figures are None and ``stable`` is False.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexrt.sim.linearloop import LinearLoop

GAIN_SPAN = 100.0  # gains are searched in [1 / GAIN_SPAN, GAIN_SPAN]
GAIN_GRID = 600  # grid points each way (a factor of 1.0077 a step)
MAX_DELAY = 20.0  # [periods] delays are searched up to this
DELAY_STEP = 0.05  # [periods] grid step of the delay search
BISECTIONS = 40
FREQUENCIES = 4000  # log-spaced points of the sensitivity's frequency grid


def radius(M: np.ndarray) -> float:
    """Spectral radius (< 1: stable); inf for a matrix that is not finite."""
    if not np.all(np.isfinite(M)):
        return math.inf
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _edge(stable: Any, lo: float, hi: float) -> float:
    """The boundary between ``lo`` (stable) and ``hi`` (not), by bisection (either order)."""
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


def gain_margins(loop: LinearLoop, delay: float, start: float = 1.0) -> tuple[float, float]:
    """(lowest, highest) torque gain of the stable range around g = ``start`` at the true delay ``delay``
    [periods]; 0 or inf where the grid's end is stable. The loop matrix is affine in g: M(g) = M(0) + g (M(1) -
    M(0))."""
    M0 = loop.matrix(0.0, delay)
    D = loop.matrix(1.0, delay) - M0

    def stable(g: float) -> bool:
        return radius(M0 + g * D) < 1.0

    out = []
    for end in (start / GAIN_SPAN, start * GAIN_SPAN):
        grid = np.geomspace(start, end, GAIN_GRID + 1)
        edge = 0.0 if end < start else math.inf
        for prev, g in zip(grid[:-1], grid[1:], strict=True):
            if not stable(float(g)):
                edge = _edge(stable, float(prev), float(g))
                break
        out.append(edge)
    return out[0], out[1]


def delay_margin(loop: LinearLoop, designed: float, gain: float = 1.0) -> float:
    """The largest true delay [periods] such that every delay from ``designed`` to it is stable (inf: stable up to
    :data:`MAX_DELAY`)."""

    def stable(d: float) -> bool:
        return radius(loop.matrix(gain, d)) < 1.0

    d = designed
    while d < MAX_DELAY:
        nxt = min(MAX_DELAY, d + DELAY_STEP)
        if not stable(nxt):
            return _edge(stable, d, nxt)
        d = nxt
    return math.inf


@dataclass(frozen=True)
class ModeFigure:
    frequency_hz: float
    damping: float


def modes(M: np.ndarray, T: float) -> list[ModeFigure]:
    """Every closed-loop mode of the loop matrix (sampled at ``T`` [s]), least damped first; one per complex pair."""
    out = []
    for z in np.linalg.eigvals(M):
        if abs(z) < 1e-12 or z.imag < -1e-12:
            continue
        s = np.log(complex(z)) / T
        # Python floats (np.log gives numpy scalars): a damping feeds R3's value and its ``met``, which check --json
        # prints and json cannot serialise a numpy bool
        out.append(ModeFigure(float(abs(s.imag) / (2 * math.pi)), float(-s.real / abs(s)) if abs(s) > 0 else 1.0))
    return sorted(out, key=lambda m: m.damping)


def sensitivity(loop: LinearLoop, delay: float) -> dict[str, float]:
    """Ms and the disk margin at the torque command (module docstring), over 0 < omega <= pi / T."""
    M0 = loop.matrix(0.0, delay)
    D = loop.matrix(1.0, delay) - M0
    u, sv, vt = np.linalg.svd(D)
    b, c = u[:, 0] * sv[0], vt[0]  # D = b c^T (rank one: the gain scales the one command entering the line)
    n = M0.shape[0]
    w = np.geomspace(1e-2, math.pi / loop.T, FREQUENCIES)
    z = np.exp(1j * w * loop.T)
    eye = np.eye(n)
    L = np.array([-(c @ np.linalg.solve(zi * eye - M0, b)) for zi in z])
    S = 1.0 / (1.0 + L)
    i = int(np.argmax(np.abs(S)))
    ratio = np.max(np.abs((1.0 - L) / (1.0 + L)))
    alpha = 2.0 / ratio
    g_lo, g_hi = ((2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha)) if alpha < 2 else (0.0, math.inf)
    return {"Ms": float(np.abs(S[i])), "Ms_hz": float(w[i] / (2 * math.pi)), "disk_alpha": float(alpha),
            "disk_gain_db": [_db(g_lo), _db(g_hi)], "disk_phase_deg": float(math.degrees(2 * math.atan(alpha / 2)))}


def _db(g: float) -> float:
    return 20.0 * math.log10(g) if 0.0 < g < math.inf else (-math.inf if g <= 0.0 else math.inf)


def margins(loop: LinearLoop, gain: float, delay: float) -> dict[str, Any]:
    """Every margin of one loop with the true plant's torque gain ``gain`` and true delay ``delay`` [periods], as
    check reports them: radius, stable, the stable range of gains (factor and dB), delay margin, least-damped mode,
    Ms and disk margin (at the design's own gain 1: the loop as the controller knows it)."""
    M = loop.matrix(gain, delay)
    r = radius(M)
    least = modes(M, loop.T)[0]
    out: dict[str, Any] = {"radius": r, "stable": r < 1.0,
                           "least_damped": {"frequency_hz": least.frequency_hz, "damping": least.damping}}
    if r >= 1.0:
        return {**out, "gain": None, "gain_db": None, "delay_margin": None, "sensitivity": None}
    lo, hi = gain_margins(loop, delay, gain)
    return {**out, "gain": [lo, hi], "gain_db": [_db(lo), _db(hi)], "delay_margin": delay_margin(loop, delay, gain),
            "sensitivity": sensitivity(loop, delay)}
