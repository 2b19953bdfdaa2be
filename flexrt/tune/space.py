"""The search space of a controller: which of its fields a trial sets, and the config with a trial's values.

Parameter names are the controller's field paths (``k1`` .. ``k4``, ``kappa``, ``filter.wn``, ``torque_lowpass``,
``observer.radius``, ``observer.delay_aware``, ``observer.friction_in_model``, ``predictor``); what a kind has
no use for is not searched (smc has no command filter and no kappa; only cfb_delta has kappa and the predictor).
A trial's observer is the matched-channel pole placement with a Butterworth pattern of the sampled radius, so
that the observer is one number whatever the configured controller had (the paper's raw gains included).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

from flexrt.config import ObserverDesignConfig, RunConfig, validate
from flexrt.config.sections import ControllerConfig
from flexrt.config.tune import TuneConfig


class Suggests(Protocol):
    """What an Optuna trial offers (``optuna.Trial``), as far as the space uses it."""

    def suggest_float(self, name: str, low: float, high: float, *, log: bool = ...) -> float: ...

    def suggest_categorical(self, name: str, choices: Any) -> Any: ...


def suggest(trial: Suggests, tune: TuneConfig, cc: ControllerConfig, delay_periods: int,
            nyquist: float = math.inf) -> dict[str, Any]:
    """One point of the space, sampled by ``trial`` (conditional: ``predictor`` only with a delay-aware observer
    and a one-period delay, as the config's checks require); frequencies up to ``nyquist`` [rad/s] at most."""
    p: dict[str, Any] = {f"k{i + 1}": trial.suggest_float(f"k{i + 1}", *tune.k[i], log=True) for i in range(4)}
    if cc.kind == "cfb_delta":
        p["kappa"] = trial.suggest_float("kappa", *tune.kappa, log=True)
    if cc.kind != "smc_backstepping":
        p["filter.wn"] = trial.suggest_float("filter.wn", *_below(tune.wn, nyquist), log=True)
    if tune.torque_lowpass is not None:
        p["torque_lowpass"] = trial.suggest_float("torque_lowpass", *_below(tune.torque_lowpass, nyquist), log=True)
    if tune.observer_radius is not None:
        p["observer.radius"] = trial.suggest_float("observer.radius", *_below(tune.observer_radius, nyquist),
                                                   log=True)
    if tune.structure:
        p["observer.delay_aware"] = trial.suggest_categorical("observer.delay_aware", [True, False])
        p["observer.friction_in_model"] = trial.suggest_categorical("observer.friction_in_model", [True, False])
        if cc.kind == "cfb_delta" and delay_periods == 1 and p["observer.delay_aware"]:
            p["predictor"] = trial.suggest_categorical("predictor", [True, False])
    return p


def _below(span: tuple[float, float], nyquist: float) -> tuple[float, float]:
    return span[0], min(span[1], nyquist)


def start_point(tune: TuneConfig, cc: ControllerConfig) -> dict[str, Any]:
    """The configured controller's own values of the searched fields: the study's first trial, so that the search
    starts from the user's design. A field the design has no value for in the space (raw observer gains, no
    torque low-pass) or whose value lies outside its range starts at the range's geometric centre: a fixed point
    rather than a random one, so that the structures :func:`start_points` adds are compared on equal terms."""
    values: dict[str, Any] = {f"k{i + 1}": v for i, v in enumerate(cc.k)}
    spans: dict[str, tuple[float, float] | None] = {f"k{i + 1}": tune.k[i] for i in range(4)}
    if cc.kind == "cfb_delta":
        values["kappa"], spans["kappa"] = cc.kappa, tune.kappa
    if cc.kind != "smc_backstepping":
        values["filter.wn"], spans["filter.wn"] = cc.filter.wn, tune.wn
    values["torque_lowpass"], spans["torque_lowpass"] = cc.torque_lowpass, tune.torque_lowpass
    design = cc.observer.design
    own_radius = design.radius if design is not None and design.pattern == "butterworth" else None
    values["observer.radius"], spans["observer.radius"] = own_radius, tune.observer_radius
    out: dict[str, Any] = {}
    for key, span in spans.items():
        if span is None:
            continue
        v = values[key]
        out[key] = v if v is not None and span[0] <= v <= span[1] else math.sqrt(span[0] * span[1])
    if tune.structure:
        out["observer.delay_aware"] = cc.observer.delay_aware
        out["observer.friction_in_model"] = cc.observer.friction_in_model
        if cc.kind == "cfb_delta" and cc.observer.delay_aware:
            out["predictor"] = cc.predictor
    return out


def start_points(tune: TuneConfig, cc: ControllerConfig, delay_periods: int) -> list[dict[str, Any]]:
    """:func:`start_point` first; with ``structure`` searched, then the same gains under each other combination
    of the structural switches, so that the sampler sees every structure from the start (each is a different
    controller: a random start finds the good one of six late, if at all)."""
    first = start_point(tune, cc)
    if not tune.structure:
        return [first]
    out = [first]
    for delay_aware in (True, False):
        for friction in (True, False):
            predictors = (True, False) if cc.kind == "cfb_delta" and delay_periods == 1 and delay_aware else (None,)
            for predictor in predictors:
                p = {**first, "observer.delay_aware": delay_aware, "observer.friction_in_model": friction}
                p.pop("predictor", None)
                if predictor is not None:
                    p["predictor"] = predictor
                if p != first:
                    out.append(p)
    return out


def apply(cfg: RunConfig, name: str, params: dict[str, Any]) -> RunConfig:
    """``cfg`` with controller ``name``'s fields set from ``params`` (names as :func:`suggest` gives them),
    validated like a loaded config."""
    cc = cfg.controllers[name]
    k = tuple(float(params.get(f"k{i + 1}", cc.k[i])) for i in range(4))
    observer = cc.observer
    if "observer.radius" in params:
        channel = observer.design.channel if observer.design is not None else 4
        design = ObserverDesignConfig(channel=channel, pattern="butterworth", radius=float(params["observer.radius"]))
        observer = dataclasses.replace(observer, design=design, gains=None)
    observer = dataclasses.replace(
        observer,
        delay_aware=bool(params.get("observer.delay_aware", observer.delay_aware)),
        friction_in_model=bool(params.get("observer.friction_in_model", observer.friction_in_model)))
    predictor = bool(params.get("predictor", cc.predictor if observer.delay_aware else False))
    new = dataclasses.replace(
        cc, k=k, kappa=float(params.get("kappa", cc.kappa)),
        filter=dataclasses.replace(cc.filter, wn=float(params.get("filter.wn", cc.filter.wn))),
        torque_lowpass=float(params["torque_lowpass"]) if "torque_lowpass" in params else cc.torque_lowpass,
        predictor=predictor, observer=observer)
    return validate(dataclasses.replace(cfg, controllers={**cfg.controllers, name: new}))
