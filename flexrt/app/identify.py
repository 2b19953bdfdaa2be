"""``flexrt identify``: excite the arm over the real bus, fit the model to both encoders, write what was found.

Flow of :func:`identify`:

1. the run's config (:func:`~flexrt.ident.step.identification_config`: both encoders, the hold's reference, the
   master's position limits, the length);
2. the excitation through the real machinery: on the emulator, :func:`~flexrt.app.hil.run_hil` with the controller
   process as ``flexrt run --excite`` (bus, emulated drive, bring-up, timing, stop sequence and flight recorder as
   in ``flexrt hil``); on a real drive, :func:`~flexrt.app.run.execute` with the excitation step. Its run folder is
   ``DIR/bench``;
3. the fit (:func:`fit_run`) on the controller's records alone, with the config as the controller side sees it
   (:func:`~flexrt.ident.step.controller_view`: no ``plant.perturbation``, the emulated arm's secret);
4. ``identify.json``, ``identified.yaml``, ``validation.png``, ``excitation.png`` in ``DIR``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from flexrt.config import RunConfig
from flexrt.errors import IdentifyError
from flexrt.ident import report
from flexrt.ident.assess import assess
from flexrt.ident.data import load_run
from flexrt.ident.fit import least_squares
from flexrt.ident.step import (
    ExcitationStep,
    controller_view,
    excitation_factory,
    identification_config,
    run_duration,
)
from flexrt.ident.validate import validate
from flexrt.model.build import drive_scaling, nominal_params
from flexrt.model.scaling import TWO_PI

MIN_FIT_SECONDS = 1.0  # less estimation data than this cannot be fitted at all
BENCH = "bench"


@dataclass
class IdentifyResult:
    summary: dict[str, Any]
    out_dir: Path
    run_error: str | None  # how the excitation run ended, if not completed


def identify(cfg: RunConfig, config_path: Path, out: Path, *, target: Literal["emulator", "drive"] = "emulator",
             log: Any = print) -> IdentifyResult:
    """Steps 1-4 of the module docstring; IdentifyError when there is nothing to fit."""
    run_cfg = identification_config(cfg)
    bench = out / BENCH
    duration = run_duration(run_cfg)
    log(f"flexrt identify: {run_cfg.identify.excitation} excitation, {run_cfg.identify.amplitude:g} N m peak, "
        f"{run_cfg.identify.duration:g} s, link within {list(run_cfg.identify.link_limits)} rad, on the {target}")
    if target == "emulator":
        from flexrt.app.hil import run_hil

        res = run_hil(run_cfg, config_path, bench, duration=duration, report=False, controller_args=("--excite",),
                      echo_children=False, log=log)
        error = res.controller_error
        if res.interrupted:
            raise KeyboardInterrupt
    else:
        from flexrt.app.run import execute

        outcome = execute(run_cfg, bench, duration=duration, step_factory=excitation_factory, log=log)
        error = None if outcome.error is None else str(outcome.error)
    records = bench / "records.npz"
    if not records.exists():
        raise IdentifyError(f"the excitation run wrote no records ({error or 'see ' + str(bench)})")
    summary = fit_run(controller_view(run_cfg), records, out, run_error=error)
    return IdentifyResult(summary, out, error)


def guard_trip(records: Path, cfg: RunConfig) -> float | None:
    """Control time [s] the step's position guard tripped in the run of ``records`` (None: it did not): the step
    replayed on the recorded link angles (it is deterministic in them), so that the fit knows what the step did."""
    with np.load(records) as r:
        k, y = r["k"], r["y"]
    ctl = k >= 0
    step = ExcitationStep(cfg)
    ys = y[ctl]
    step.reset(float(ys[0]) if ys.size and np.isfinite(ys[0]) else None)
    for kk, yy in zip(k[ctl].tolist(), ys.tolist(), strict=True):
        step(kk, yy if yy == yy else None)
        if step.tripped_at is not None:
            return step.tripped_at
    return None


def fit_run(cfg: RunConfig, records: Path, out: Path, run_error: str | None = None) -> dict[str, Any]:
    """Fit the excitation in ``records`` (records.npz) with ``cfg`` (the controller's view), write the outputs into
    ``out`` and return identify.json's content. Reads nothing of ``cfg.plant.perturbation``."""
    i = cfg.identify
    fs = cfg.rate_hz
    start, n_exc = round(i.settle * fs), round(i.duration * fs)
    whole = load_run(records, cfg, 0, start + n_exc + round(1.0 * fs))
    tripped_at = guard_trip(records, cfg)
    trip = None if tripped_at is None else round(tripped_at * fs) - start
    used = max(0, min(n_exc, whole.data.y.size - start, n_exc if trip is None else trip))
    n_est = round(used * (1.0 - i.holdout))
    if n_est < MIN_FIT_SECONDS * fs:
        why = f"the position guard stopped it at t = {tripped_at:.2f} s" if tripped_at is not None else (
            run_error or "the run ended early")
        raise IdentifyError(f"too short: {max(0, used) / fs:.2f} s of excitation recorded ({why}); "
                            f"at least {MIN_FIT_SECONDS / (1 - i.holdout):.2g} s are needed")
    ex = load_run(records, cfg, start, start + n_est)
    ex.data.use = ~ex.gap
    nominal = nominal_params(cfg)
    est = least_squares(ex.data, nominal)
    val_ex = load_run(records, cfg, start + n_est, start + used)
    val = validate(est, val_ex.data, nominal) if val_ex.data.y.size > 0.5 * fs else None
    counts_per_rad = drive_scaling(cfg).counts_per_rev_link / TWO_PI
    assessment = assess(est, ex, counts_per_rad, tripped_at)
    if run_error is not None and tripped_at is None:
        assessment.warnings.insert(0, f"the excitation run stopped early, after {used / fs:.1f} of {i.duration:g} s: "
                                      f"{run_error}")
    wd = whole.data
    link_range = [float(np.nanmin(wd.y)), float(np.nanmax(wd.y))] if wd.y.size else []
    facts = {"excitation": {"kind": i.excitation, "amplitude_N_m": i.amplitude, "band_Hz": list(i.band),
                            "seconds_planned": i.duration, "seconds_used": used / fs,
                            "seconds_fitted": n_est / fs, "rate_hz": fs},
             "link_range_rad": link_range, "link_limits_rad": list(i.link_limits),
             "guard_tripped_at_s": tripped_at, "run_error": run_error,
             "missed_samples": ex.missing + val_ex.missing}
    data = report.summary(cfg, est, assessment, val, facts)
    out.mkdir(parents=True, exist_ok=True)
    report.write(out, data, report.plant_section(cfg, est))
    if val is not None:
        report.plot_validation(val, out / "validation.png")
    t = np.arange(wd.y.size) / fs
    report.plot_excitation(t, wd.y, wd.qm, wd.u, i.link_limits, out / "excitation.png")
    return json.loads(json.dumps(data))
