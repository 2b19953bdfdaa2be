"""R1-R5 of the ``margins:`` section (:mod:`flexrt.config.margins`) for one controller: met or not, and by how much.

Each requirement is reduced to one number that is <= 0 when it is met (Optuna's constraint convention), so that a
search can be steered towards it as well as judged by it:

- R1 gain: max over the plants and a grid of gains across the required range of (spectral radius - 1);
- R2 delay: the same over a grid of true delays from the designed one to ``delay_periods``;
- R3 damping: ``min_damping`` - the least damping ratio of any closed-loop mode at any plant;
- R4 wider corners: max over the +/- ``wide_spread`` corners of (radius - 1);
- R5 drive train: max over the plants, the drive-train mode added, of (radius - 1).

The plants are the nominal model and its 16 +/- ``spread`` corners; the controller is linearised once
(:mod:`flexrt.sim.linearloop`), so all of R1-R5 cost about a second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.config.margins import MarginsConfig
from flexrt.model.build import mode, nominal_params
from flexrt.sim.linearloop import Controller, linear_controller, linear_loop
from flexrt.sim.margins import modes, radius
from flexrt.sim.trial import PARAMS, corner_factors

GAIN_POINTS = 41  # gains checked across a required range (geometric, ends included)
DELAY_STEP = 0.1  # [periods] delays checked from the designed one to R2's


@dataclass(frozen=True)
class Requirement:
    name: str  # R1 .. R5
    what: str  # e.g. "gain [0.5, 2] at nominal, [0.7, 1.4] at the corners"
    value: float  # <= 0: met
    where: str  # the plant (and gain or delay) where the value was found

    @property
    def met(self) -> bool:
        return bool(self.value <= 0.0)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "what": self.what, "value": self.value, "met": self.met, "where": self.where}


def _worst(items: list[tuple[float, str]]) -> tuple[float, str]:
    v, where = max(items, key=lambda t: t[0] if math.isfinite(t[0]) else math.inf)
    return (v if math.isfinite(v) else 1e6), where


def requirements(cfg: RunConfig, name: str, m: MarginsConfig | None = None,
                 ctrl: Controller | None = None) -> list[Requirement]:
    """R1-R5 of controller ``name`` (those ``m`` turns on; default the config's ``margins:``)."""
    m = m or cfg.margins
    ctrl = ctrl or linear_controller(cfg, name)
    nominal = nominal_params(cfg)
    corners = corner_factors(m.spread)
    labels = ["nominal", *(_label(c) for c in corners)]
    plants = [nominal, *(nominal.perturbed(*c) for c in corners)]
    loops = [linear_loop(cfg, name, p, ctrl) for p in plants]
    designed = float(cfg.sensing.delay_periods)
    out: list[Requirement] = []
    if m.gain_nominal is not None or m.gain_corners is not None:
        items = []
        for i, loop in enumerate(loops):
            span = m.gain_nominal if i == 0 else m.gain_corners
            if span is None:
                continue
            M0 = loop.matrix(0.0, designed)
            D = loop.matrix(1.0, designed) - M0
            for g in np.geomspace(span[0], span[1], GAIN_POINTS):
                items.append((radius(M0 + g * D) - 1.0, f"{labels[i]}, gain {g:.3g}"))
        v, where = _worst(items)
        out.append(Requirement("R1", f"gain {_span(m.gain_nominal)} at nominal, {_span(m.gain_corners)} at the "
                                     f"+/-{100 * m.spread:g} % corners", v, where))
    if m.delay_periods is not None:
        delays = np.arange(designed, m.delay_periods + 1e-9, DELAY_STEP) if m.delay_periods > designed else []
        items = [(radius(loop.matrix(1.0, float(d))) - 1.0, f"{labels[i]}, delay {d:.2f}")
                 for i, loop in enumerate(loops) for d in [*delays, m.delay_periods]]
        v, where = _worst(items)
        out.append(Requirement("R2", f"true delay up to {m.delay_periods:g} periods", v, where))
    if m.min_damping is not None:
        items = []
        for i, loop in enumerate(loops):
            least = modes(loop.matrix(1.0, designed), cfg.period)[0]
            items.append((m.min_damping - least.damping, f"{labels[i]}, {least.frequency_hz:.1f} Hz "
                                                          f"zeta {least.damping:.3f}"))
        v, where = _worst(items)
        out.append(Requirement("R3", f"every mode at zeta >= {m.min_damping:g}", v, where))
    if m.wide_spread is not None:
        items = [(radius(linear_loop(cfg, name, nominal.perturbed(*c), ctrl).matrix(1.0, designed)) - 1.0,
                  _label(c, m.wide_spread)) for c in corner_factors(m.wide_spread)]
        v, where = _worst(items)
        out.append(Requirement("R4", f"stable at every +/-{100 * m.wide_spread:g} % corner", v, where))
    if m.drive_train is not None:
        train = mode(replace(cfg, plant=replace(cfg.plant, drive_train=m.drive_train)), "drive_train")
        items = [(radius(linear_loop(cfg, name, p, ctrl, drive_train=train).matrix(1.0, designed)) - 1.0,
                  labels[i]) for i, p in enumerate(plants)]
        v, where = _worst(items)
        dt = m.drive_train
        freq = f"{dt.frequency_ratio:g}x the joint's" if dt.frequency_ratio is not None else f"{dt.frequency_hz:g} Hz"
        out.append(Requirement("R5", f"drive-train mode at {freq} frequency, zeta {dt.damping:g}", v, where))
    return out


def _span(s: tuple[float, float] | None) -> str:
    return "-" if s is None else f"[{s[0]:g}, {s[1]:g}]"


def _label(c: Any, spread: float | None = None) -> str:
    """``corner I+ J- K- MgL+`` (each parameter above or below nominal), with the spread when it is not R1's."""
    signs = " ".join(f"{p}{'+' if v > 0 else '-'}" for p, v in zip(PARAMS, c, strict=True))
    return f"corner {signs}" + ("" if spread is None else f" of +/-{100 * spread:g} %")


def describe(m: MarginsConfig) -> list[str]:
    """One line per requirement ``m`` turns on (what a report records of the margins it held designs to)."""
    out = []
    if m.gain_nominal is not None or m.gain_corners is not None:
        out.append(f"R1 stable for a torque gain in {_span(m.gain_nominal)} at nominal and {_span(m.gain_corners)} "
                   f"at every +/-{100 * m.spread:g} % corner")
    if m.delay_periods is not None:
        out.append(f"R2 stable for a true delay up to {m.delay_periods:g} periods")
    if m.min_damping is not None:
        out.append(f"R3 every closed-loop mode at zeta >= {m.min_damping:g}")
    if m.wide_spread is not None:
        out.append(f"R4 stable at every +/-{100 * m.wide_spread:g} % corner")
    if m.drive_train is not None:
        dt = m.drive_train
        at = f"{dt.frequency_ratio:g}x the joint's" if dt.frequency_ratio is not None else f"{dt.frequency_hz:g} Hz"
        out.append(f"R5 stable with a drive-train mode at {at} frequency, zeta {dt.damping:g}, inertia fraction "
                   f"{dt.inertia_fraction:g}")
    return out
