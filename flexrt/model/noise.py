"""Encoder noise: a normal number of counts added to each encoder reading before it is quantised.

Sample k's noise is drawn from its own generator, seeded by (seed, k), so it is the same number wherever sample k
is read: in the offline simulation, in each plant of a compiled batch (a time table, :mod:`flexrt.sim.compiled`)
and in the emulated drive's k-th latch after the brake opens.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EncoderNoise:
    """Noise of std ``counts`` [counts] on the link and on the motor encoder, sample k at t = k ``period`` [s]."""

    counts: float
    seed: int
    period: float

    def at(self, k: int) -> tuple[float, float]:
        """(link, motor) noise [counts] of sample k."""
        v = np.random.default_rng((self.seed, k)).normal(0.0, self.counts, 2)
        return float(v[0]), float(v[1])

    def __call__(self, t: float) -> tuple[float, float]:
        """The noise of the sample at time t = k period [s] (a time function, as the compiled batch tabulates)."""
        return self.at(max(0, round(t / self.period)))
