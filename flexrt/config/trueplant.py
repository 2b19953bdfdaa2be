"""The true plant's departures from the design model: what a real arm and drive do that the model leaves out.

The controllers always design from the nominal model (``plant`` I, J, K, MgL and friction); these options change
only the arm that is simulated, linearised by ``flexrt check`` and played by the emulated drive, so that a design
can be tried on an arm that differs from what it believes (docs/design.md, "Margins"):

- ``torque_gain``: the plant receives ``torque_gain`` x the commanded torque (a drive's or motor's kt error);
- ``delay_periods``: the true transport delay from a sample to its torque, fractional periods included (null: the
  designed ``sensing.delay_periods``);
- ``drive_train``: a motor-side mode, an extra inertia and spring between the motor rotor and the joint's spring;
- ``link_mode``: a second link-side mode, an extra inertia and spring beyond the link encoder;
- ``encoder_noise``: normal noise [counts, std] added to each encoder reading before it is quantised.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ModeConfig:
    """An unmodelled mode: a share ``inertia_fraction`` of the motor's (or link's) inertia moved beyond a spring
    and damper whose free-free mode (the two inertias against each other) has the given frequency and damping.

    The frequency is ``frequency_ratio`` x the nominal joint's free-free frequency sqrt(K (1/I + 1/J)) (38.6 Hz for
    the paper's arm), or ``frequency_hz`` when that is given instead; exactly one of the two is set.
    """

    frequency_ratio: float | None = None  #: the mode's frequency as a multiple of the nominal joint's free-free one
    frequency_hz: float | None = None  #: [Hz] the mode's frequency (instead of frequency_ratio)
    damping: float = 0.02  #: damping ratio of the mode
    inertia_fraction: float = 0.5  #: the share of J (drive train) or I (link) beyond the extra spring


TRUE_PLANT_BOUNDS: dict[str, str] = {
    "plant.torque_gain": "(0, 100]",
    "plant.delay_periods": "[0, 100] periods",
    "plant.encoder_noise": "[0, 1e6] counts",
    "plant.noise_seed": "[0, 4294967295]",
    "plant.drive_train.frequency_ratio": "(0, 1000]",
    "plant.drive_train.frequency_hz": "(0, 1e6] Hz",
    "plant.drive_train.damping": "[0, 10]",
    "plant.drive_train.inertia_fraction": "(0, 1)",
    "plant.link_mode.frequency_ratio": "(0, 1000]",
    "plant.link_mode.frequency_hz": "(0, 1e6] Hz",
    "plant.link_mode.damping": "[0, 10]",
    "plant.link_mode.inertia_fraction": "(0, 1)",
}


def mode_errors(mode: ModeConfig | None, path: str) -> list[str]:
    """What is wrong with a mode beyond its fields' ranges (``path: ...`` lines; empty when it is fine)."""
    if mode is None:
        return []
    if (mode.frequency_ratio is None) == (mode.frequency_hz is None):
        return [f"{path}: give exactly one of frequency_ratio and frequency_hz"]
    return []
