"""The ``margins:`` section: the robustness a design is held to, checked at the nominal plant and every corner.

R1-R5 (docs/design.md, "Margins"), each checked on the linearised sampled loop at the nominal model and at the 16
corners of I, J, K, MgL at +/- ``spread``; null turns one off:

- R1 ``gain_nominal`` / ``gain_corners``: stable for every torque gain in the range (a kt error), at nominal / at
  every corner;
- R2 ``delay_periods``: stable for every true transport delay from the designed one up to this [periods];
- R3 ``min_damping``: every closed-loop mode at least this damping ratio;
- R4 ``wide_spread``: stable at every corner of this wider spread (performance is still scored at ``spread``);
- R5 ``drive_train``: stable with this motor-side mode in the plant (:class:`~flexrt.config.trueplant.ModeConfig`).

``flexrt tune`` and ``benchmarks/rate_redesign.py`` use them as constraints (the defaults are R1-R5 as above), and
``flexrt check`` fails a controller with ``require_margins: true`` that misses one.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexrt.config.trueplant import ModeConfig, mode_errors
from flexrt.errors import ConfigError

Span = tuple[float, float]


@dataclass(frozen=True)
class MarginsConfig:
    """R1-R5 (module docstring); null turns one off."""

    #: the corners R1-R3 and R5 are checked at: I, J, K, MgL each at nominal x (1 +/- spread), and the nominal plant
    spread: float = 0.15
    gain_nominal: Span | None = (0.5, 2.0)  #: R1: the torque gains stable at the nominal plant (+/-6 dB)
    gain_corners: Span | None = (0.7, 1.4)  #: R1: the torque gains stable at every corner (+/-3 dB)
    #: [periods] R2: stable for every true transport delay from the designed one up to this
    delay_periods: float | None = 3.0
    min_damping: float | None = 0.1  #: R3: every closed-loop mode at least this damping ratio
    #: R4: stable at every corner of this wider spread (performance is still scored at ``spread``)
    wide_spread: float | None = 0.30
    #: R5: stable with this motor-side mode in the plant
    drive_train: ModeConfig | None = ModeConfig(frequency_ratio=3.0, damping=0.02)


MARGINS_BOUNDS: dict[str, str] = {
    "margins.spread": "[0, 0.9)",
    "margins.gain_nominal[*]": "(0, 100]",
    "margins.gain_corners[*]": "(0, 100]",
    "margins.delay_periods": "[0, 20] periods",
    "margins.min_damping": "[0, 1]",
    "margins.wide_spread": "[0, 0.9)",
    "margins.drive_train.frequency_ratio": "(0, 1000]",
    "margins.drive_train.frequency_hz": "(0, 1e6] Hz",
    "margins.drive_train.damping": "[0, 10]",
    "margins.drive_train.inertia_fraction": "(0, 1)",
}


def check_margins(m: MarginsConfig) -> None:
    """Each gain range low <= 1 <= high (the design itself, g = 1, is inside it). Raises ConfigError."""
    for key, span in (("gain_nominal", m.gain_nominal), ("gain_corners", m.gain_corners)):
        if span is not None and not span[0] <= 1.0 <= span[1]:
            raise ConfigError(f"margins.{key}: needs low <= 1 <= high (the design's own gain), got "
                              f"[{span[0]:g}, {span[1]:g}]")
    for err in mode_errors(m.drive_train, "margins.drive_train"):
        raise ConfigError(err)
