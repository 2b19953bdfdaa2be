"""The config of a latch jitter (``sensing.latch_jitter``, ``emulator.latch_delay``): its own section type, beside
:mod:`flexrt.config.sections`, which is near its size limit."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class JitterConfig:
    """A distribution of sampling-instant offsets [us] (docs/design.md "Time-stamped samples"): none, uniform on
    [low_us, high_us], or normal (mean_us, std_us; as a delay, clipped at 0), drawn i.i.d. per sample from ``seed``."""

    kind: Literal["none", "uniform", "normal"] = "none"
    low_us: float = 0.0
    high_us: float = 100.0
    mean_us: float = 0.0
    std_us: float = 25.0
    seed: int = 0
