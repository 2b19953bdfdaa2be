"""The true-plant options the equality tests run, one table for the offline (tests/sim/test_true_plant.py) and the
bench (tests/app/test_bench_true_plant.py) side."""

from __future__ import annotations

from flexrt.config.trueplant import ModeConfig

DRIVE_TRAIN = ModeConfig(frequency_ratio=3.0, damping=0.02)
LINK_MODE = ModeConfig(frequency_ratio=2.5, damping=0.05, inertia_fraction=0.3)
SINGLE: dict[str, dict[str, object]] = {
    "torque_gain 0.7": {"torque_gain": 0.7},
    "delay 1.5": {"delay_periods": 1.5},
    "delay 2 (one extra period)": {"delay_periods": 2.0},
    "delay 2.3": {"delay_periods": 2.3},
    "drive_train": {"drive_train": DRIVE_TRAIN},
    "link_mode": {"link_mode": LINK_MODE},
    "encoder_noise": {"encoder_noise": 2.0, "noise_seed": 5},
}
SIM_ONLY = {"delay 0.5": {"delay_periods": 0.5}}  # a drive applies a torque one period after its sample at best
EVERYTHING = {"torque_gain": 0.7, "delay_periods": 1.5, "drive_train": DRIVE_TRAIN, "link_mode": LINK_MODE,
              "encoder_noise": 2.0, "noise_seed": 5}
