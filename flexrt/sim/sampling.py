"""The sampling instants of an offline run: the latch jitter it plays and the stamps its controller is given.

A drive latches sample k at t_k = k T + delta_k, off the grid by its SYNC's path (``sensing.latch_jitter``, drawn
i.i.d.; plant time starts at sample 0's latch, so delta_0 = 0, as on the bench where the brake opens at the SYNC
of sample 0). With ``sensing.timestamps`` the control step is told each sample's offset as a stamp would give it:
the true offset plus a normal stamp error of std ``sensing.stamp_error_us`` on each stamp, sample 0's included
(the grid origin is a stamp too). Without, it is told nothing (0: k T assumed). :func:`~flexrt.sim.closed_loop.simulate`
plays them; the Monte Carlo batch samples on the grid.
"""

from __future__ import annotations

import numpy as np

from flexrt.config import RunConfig
from flexrt.model.jitter import Jitter

STAMP_SEED_OFFSET = 1  # the stamp error's generator: the jitter's seed + this (independent of the jitter)


def sample_offsets(cfg: RunConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(true offsets delta_k [s], the offsets the step is given [s]) of ``n`` samples; zeros without jitter/stamps."""
    s = cfg.sensing
    true = Jitter(s.latch_jitter).draw(n)
    true = true - true[0] if n else true
    if s.timestamps == "none":
        return true, np.zeros(n)
    stamps = true.copy()
    if s.stamp_error_us > 0.0:
        rng = np.random.default_rng(s.latch_jitter.seed + STAMP_SEED_OFFSET)
        stamps = stamps + rng.normal(0.0, s.stamp_error_us * 1e-6, n)
    return true, stamps - stamps[0] if n else stamps
