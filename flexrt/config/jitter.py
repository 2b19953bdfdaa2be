"""The config of a latch jitter (``sensing.latch_jitter``, ``emulator.latch_delay``): one section type that both
the simulated arm's sensing and the emulated drive use."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class JitterConfig:
    """A distribution of sampling-instant offsets [us] (docs/design.md "Time-stamped samples"): none, uniform on
    [low_us, high_us], or normal (mean_us, std_us; as a delay, clipped at 0), drawn i.i.d. per sample from ``seed``."""

    kind: Literal["none", "uniform", "normal"] = "none"  #: the distribution: none, uniform or normal
    low_us: float = 0.0  #: [us] uniform: the lowest offset
    high_us: float = 100.0  #: [us] uniform: the highest offset
    mean_us: float = 0.0  #: [us] normal: the mean offset
    std_us: float = 25.0  #: [us] normal: the offsets' standard deviation
    seed: int = 0  #: seed of the draws
