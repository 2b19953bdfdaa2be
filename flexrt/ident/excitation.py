"""Excitation torques for identification: a multisine (random phases, flat amplitude spectrum over a band) or a
PRBS, scaled to a given peak, with raised-cosine tapers so that the torque never steps.

Both are deterministic functions of their seed: the same config excites the arm the same way every time.
"""

from __future__ import annotations

import math

import numpy as np

TAPER = 0.5  # [s] raised-cosine fade in and out of the excitation


def multisine(amplitude: float, band: tuple[float, float], duration: float, rate_hz: float, seed: int) -> np.ndarray:
    """Samples at ``rate_hz`` over ``duration`` [s] of a sum of equal sines on the harmonics of 1 / (duration / n)
    within ``band`` [Hz], random phases from ``seed``, scaled to peak ``amplitude`` [N m]."""
    n = max(1, round(duration * rate_hz))
    t = np.arange(n) / rate_hz
    base = 1.0 / min(duration, 10.0)  # line spacing [Hz]: repeats every 10 s at most, so lines stay distinct
    k0, k1 = max(1, math.ceil(band[0] / base)), math.floor(band[1] / base)
    freqs = base * np.arange(k0, max(k0, k1) + 1)
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0.0, 2.0 * math.pi, freqs.size)
    x = np.zeros(n)
    for f, ph in zip(freqs, phases, strict=True):
        x += np.sin(2.0 * math.pi * f * t + ph)
    return _scaled(x * _taper(t, duration), amplitude)


def prbs(amplitude: float, band: tuple[float, float], duration: float, rate_hz: float, seed: int) -> np.ndarray:
    """A random binary +/- ``amplitude`` [N m] held for 1 / (2 band[1]) s per bit (its spectrum reaches band[1] Hz),
    from ``seed``; the low band edge needs no shaping (a PRBS is white down to 1 / its length)."""
    n = max(1, round(duration * rate_hz))
    hold = max(1, round(rate_hz / (2.0 * band[1])))
    rng = np.random.default_rng(seed)
    bits = rng.choice((-1.0, 1.0), size=n // hold + 1)
    x = np.repeat(bits, hold)[:n]
    t = np.arange(n) / rate_hz
    return amplitude * x * _taper(t, duration)


def _taper(t: np.ndarray, duration: float) -> np.ndarray:
    w = min(TAPER, duration / 4.0)
    up = np.clip(t / w, 0.0, 1.0)
    down = np.clip((duration - t) / w, 0.0, 1.0)
    return 0.25 * (1.0 - np.cos(math.pi * up)) * (1.0 - np.cos(math.pi * down))


def _scaled(x: np.ndarray, peak: float) -> np.ndarray:
    m = float(np.max(np.abs(x))) if x.size else 0.0
    return x * (peak / m) if m > 0.0 else x


def excitation(kind: str, amplitude: float, band: tuple[float, float], duration: float, rate_hz: float,
               seed: int) -> np.ndarray:
    """The ``identify.excitation`` signal by name (``multisine`` or ``prbs``) [N m], one value per period."""
    return (multisine if kind == "multisine" else prbs)(amplitude, band, duration, rate_hz, seed)
