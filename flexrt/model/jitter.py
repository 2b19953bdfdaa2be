"""Offsets of the sampling instants from the k T grid, drawn from a :class:`~flexrt.config.JitterConfig`.

One generator for the two places that play a latch jitter: the offline simulation (``sensing.latch_jitter``, so
that ``flexrt sim`` predicts a bench whose drive latches off the grid) and the emulated drive
(``emulator.latch_delay``, an extra delay from SYNC reception to its encoder latch). Deterministic from the seed.
"""

from __future__ import annotations

import numpy as np

from flexrt.config import JitterConfig

BLOCK = 4096  # offsets drawn at a time (one numpy call per block, none per sample)


class Jitter:
    """Draws offsets [s] one per call of :meth:`next`; ``delay``: clipped at 0 (a latch never precedes its cause)."""

    def __init__(self, cfg: JitterConfig, delay: bool = False) -> None:
        self.cfg = cfg
        self.delay = delay
        self.on = cfg.kind != "none"
        self._rng = np.random.default_rng(cfg.seed)
        self._block: list[float] = []
        self._i = 0

    def next(self) -> float:
        """The next offset [s]; 0.0 for kind none."""
        if not self.on:
            return 0.0
        if self._i >= len(self._block):
            self._block = self.draw(BLOCK).tolist()
            self._i = 0
        v = self._block[self._i]
        self._i += 1
        return v

    def draw(self, n: int) -> np.ndarray:
        """``n`` offsets [s] at once (zeros for kind none)."""
        c = self.cfg
        if c.kind == "uniform":
            v = self._rng.uniform(c.low_us, c.high_us, n)
        elif c.kind == "normal":
            v = self._rng.normal(c.mean_us, c.std_us, n)
        else:
            return np.zeros(n)
        if self.delay:
            v = np.maximum(v, 0.0)
        return v * 1e-6
