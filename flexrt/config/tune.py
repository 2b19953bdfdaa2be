"""The ``tune:`` section: what ``flexrt tune`` searches and how it judges a design.

Each searched gain has a range ``[low, high]`` sampled log-uniformly (gains and frequencies are scale quantities:
a factor of two matters the same at 5 as at 500). ``torque_lowpass`` and ``observer_radius`` may be null: not
searched, the controller's own value kept. ``structure: true`` also searches the controller's structural
switches (the observer's ``delay_aware`` and ``friction_in_model``, cfb_delta's one-step ``predictor``), which a
gain-only search cannot reach from a config that has them off. Ranges of every numeric field: :data:`TUNE_BOUNDS`
(registered in :mod:`flexrt.config.bounds`); the order of each range's ends is checked by :func:`check_tune`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from flexrt.errors import ConfigError

Span = tuple[float, float]


@dataclass(frozen=True)
class TuneConfig:
    """``flexrt tune``: the searched ranges, the corner plants, the constraint and the sampler (module docstring)."""

    controller: str | None = None  #: the controller tuned (null: the first one of ``controllers``)
    #: the log-uniform search ranges [low, high] of the gains k1..k4
    k: tuple[Span, Span, Span, Span] = ((5.0, 500.0), (5.0, 500.0), (5.0, 500.0), (5.0, 500.0))
    kappa: Span = (1.0e-4, 100.0)  #: [1/s^2] cfb_delta's kappa (not searched for the other kinds)
    wn: Span = (100.0, 3000.0)  #: [rad/s] the command filter's natural frequency (not searched for smc)
    torque_lowpass: Span | None = (100.0, 3000.0)  #: [rad/s] the torque low-pass; null: kept as configured
    observer_radius: Span | None = (50.0, 2000.0)  #: [rad/s] butterworth pole radius; null: the observer kept
    structure: bool = True  #: also search delay_aware, friction_in_model and (cfb_delta) predictor
    spread: float = 0.15  #: the corner plants: I, J, K, MgL each at nominal x (1 +/- spread)
    #: constraint: the sampled closed loop's spectral radius (worst corner) and the observer's at most this. 0.995
    #: per 1 ms period is a slowest mode decaying with a time constant of 0.2 s: settled well inside the 2 s ramp-in
    max_radius: float = 0.995
    duration: float | None = None  #: [s] of simulation per trial; null: the config's ``duration``
    #: the optuna sampler: tpe (multivariate TPE) or nsga2 (NSGA-II)
    sampler: Literal["tpe", "nsga2"] = "tpe"
    seed: int | None = None  #: the sampler's seed (--seed overrides); null: random
    #: another config whose controllers are evaluated the same way, as reference points on the front's plot
    #: (relative to this config's folder)
    compare: str | None = None


TUNE_BOUNDS: dict[str, str] = {
    "tune.k[*][*]": "(0, 1e5)",
    "tune.kappa[*]": "(0, 1e6] 1/s^2",
    # a frequency range's high end may lie above the Nyquist frequency pi x rate_hz (the defaults do at a low
    # rate): it is searched up to it (flexrt.tune.space); its low end must lie below it (check_tune)
    "tune.wn[*]": "(0, 1e6] rad/s",
    "tune.torque_lowpass[*]": "(0, 1e6] rad/s",
    "tune.observer_radius[*]": "(0, 1e6] rad/s",
    "tune.spread": "[0, 0.9)",
    "tune.max_radius": "(0, 1)",
    "tune.duration": "(0, 3600] s",
    "tune.seed": "[0, 4294967295]",
}


def check_tune(t: TuneConfig, controllers: tuple[str, ...], nyquist: float) -> None:
    """Each range low < high, a frequency range's low end below ``nyquist`` [rad/s]; ``controller`` names one of
    ``controllers``. Raises ConfigError ``tune...: ...``."""
    spans: list[tuple[str, Span | None]] = [(f"tune.k[{i}]", s) for i, s in enumerate(t.k)]
    spans += [("tune.kappa", t.kappa), ("tune.wn", t.wn), ("tune.torque_lowpass", t.torque_lowpass),
              ("tune.observer_radius", t.observer_radius)]
    for path, span in spans:
        if span is not None and not span[0] < span[1]:
            raise ConfigError(f"{path}: needs low < high, got [{span[0]:g}, {span[1]:g}]")
    for path, span in spans[5:]:
        if span is not None and span[0] >= nyquist:
            raise ConfigError(f"{path}: low end {span[0]:g} rad/s is not below the Nyquist frequency pi x rate_hz "
                              f"= {nyquist:g} rad/s")
    if t.controller is not None and t.controller not in controllers:
        raise ConfigError(f"tune.controller: names no controller (have: {', '.join(controllers)})")
