"""``flexrt identify``: excite the arm over the real bus, fit the model to both encoders, write what was found.

Flow of :func:`identify`:

1. the run's config (:func:`~flexrt.ident.excitestep.identification_config`: both encoders, the hold's reference, the
   master's position limits, the length);
2. the excitation through the real machinery: on the emulator, :func:`~flexrt.app.bench.hil.run_hil` with the controller
   process as ``flexrt run --excite`` (bus, emulated drive, bring-up, timing, stop sequence and flight recorder as
   in ``flexrt hil``); on a real drive, :func:`~flexrt.app.run.execute` with the excitation step. Its run folder is
   ``DIR/bench``. A run a host stall stops early (the drive's or the master's watchdog, rightly), or on the emulator
   one whose samples stopped coming (a machine too slow or too busy for the loopback bus at the rate), is followed by
   another for the excitation time left (``DIR/bench2``, ...; at most :data:`MAX_RUNS`), so that the total never
   exceeds ``identify.duration``; a stop by the position guard or any other cause is not;
3. the fit (:func:`fit_pieces`) on the controller's records alone, with the config as the controller side sees it
   (:func:`~flexrt.ident.excitestep.controller_view`: no ``plant.perturbation``, the emulated arm's secret);
4. ``identify.json``, ``identified.yaml``, ``validation.png``, ``excitation.png`` in ``DIR``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from flexrt.config import RunConfig, validate
from flexrt.errors import IdentifyError
from flexrt.ident import report
from flexrt.ident.assess import assess
from flexrt.ident.data import Excitation, load_run
from flexrt.ident.excitestep import (
    ExcitationStep,
    controller_view,
    excitation_factory,
    identification_config,
    run_duration,
)
from flexrt.ident.fit import least_squares
from flexrt.ident.validate import validate as validate_model
from flexrt.model.build import drive_scaling, nominal_params
from flexrt.model.scaling import TWO_PI

MIN_FIT_SECONDS = 1.0  # less estimation data than this cannot be fitted at all
MAX_RUNS = 3
MIN_RUN = 2.0  # [s] of excitation left below which no further run is made


@dataclass
class Piece:
    """The usable part of one excitation run: samples [start, start + used) of its records."""

    records: Path
    cfg: RunConfig  # the run's config as the controller sees it (its duration and seed)
    start: int
    used: int
    tripped_at: float | None  # control time [s] the position guard tripped
    run_error: str | None


@dataclass
class IdentifyResult:
    summary: dict[str, Any]
    out_dir: Path
    run_error: str | None  # how the last excitation run ended, if not completed


def identify(cfg: RunConfig, config_path: Path, out: Path, *, target: Literal["emulator", "drive"] = "emulator",
             log: Any = print) -> IdentifyResult:
    """Steps 1-4 of the module docstring; IdentifyError when there is nothing to fit."""
    base = identification_config(cfg)
    i = base.identify
    log(f"flexrt identify: {i.excitation} excitation, {i.amplitude:g} N m peak, {i.duration:g} s, link within "
        f"{list(i.link_limits)} rad, on the {target}")
    pieces: list[Piece] = []
    left = i.duration
    for n in range(MAX_RUNS):
        run_cfg = identification_config(validate(dataclasses.replace(
            base, identify=dataclasses.replace(i, duration=left, seed=i.seed + n))))
        bench = out / ("bench" if n == 0 else f"bench{n + 1}")
        error = _excite(run_cfg, config_path, bench, target, log)
        if not (bench / "records.npz").exists():
            if pieces:
                break
            raise IdentifyError(f"the excitation run wrote no records ({error or 'see ' + str(bench)})")
        piece = usable(controller_view(run_cfg), bench / "records.npz", error)
        if piece.used or not pieces:  # a later run stopped before its excitation adds nothing to the fit
            pieces.append(piece)
        left -= piece.used / run_cfg.rate_hz
        if error is None or piece.tripped_at is not None or not data_lost(error, target) or left < MIN_RUN:
            break
        log(f"flexrt identify: {error}; {left:.1f} s of excitation left: another run")
    summary = fit_pieces(pieces, out)
    return IdentifyResult(summary, out, pieces[-1].run_error)


def data_lost(error: str, target: str) -> bool:
    """The run ended for lost data, not for the arm: a host stall, or (on the emulator) the samples stopped
    coming, as on a machine too slow or too busy to carry the bus at the rate. Another run goes on from there."""
    return "stall" in error or (target == "emulator" and "no samples from drive node" in error)


def _excite(run_cfg: RunConfig, config_path: Path, bench: Path, target: str, log: Any) -> str | None:
    """One excitation run into ``bench``; how it ended, if not completed."""
    duration = run_duration(run_cfg)
    if target == "emulator":
        from flexrt.app.bench.hil import run_hil

        res = run_hil(run_cfg, config_path, bench, duration=duration, report=False, controller_args=("--excite",),
                      echo_children=False, log=log)
        if res.interrupted:
            raise KeyboardInterrupt
        return res.controller_error
    from flexrt.app.run import execute

    outcome = execute(run_cfg, bench, duration=duration, step_factory=excitation_factory, log=log, mcap=True)
    if outcome.error is not None and not (bench / "records.npz").exists():  # nothing ran: its own error and exit code
        raise outcome.error
    return None if outcome.error is None else str(outcome.error)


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


def usable(cfg: RunConfig, records: Path, run_error: str | None = None) -> Piece:
    """The excitation samples of ``records`` that can be fitted: up to the guard's trip or the last sample."""
    i = cfg.identify
    fs = cfg.rate_hz
    start, n_exc = round(i.settle * fs), round(i.duration * fs)
    whole = load_run(records, cfg, 0, start + n_exc)
    tripped_at = guard_trip(records, cfg)
    trip = n_exc if tripped_at is None else round(tripped_at * fs) - start
    return Piece(records, cfg, start, max(0, min(n_exc, whole.data.y.size - start, trip)), tripped_at, run_error)


def fit_run(cfg: RunConfig, records: Path, out: Path, run_error: str | None = None) -> dict[str, Any]:
    """:func:`fit_pieces` of one run's ``records`` (records.npz), ``cfg`` as the controller sees it."""
    return fit_pieces([usable(cfg, records, run_error)], out)


def fit_pieces(pieces: list[Piece], out: Path) -> dict[str, Any]:
    """Fit the excitation of the runs ``pieces``, write the outputs into ``out`` and return identify.json's content.
    The last ``identify.holdout`` of the excitation (from the end of the last run) is kept for validation. Reads
    nothing of ``plant.perturbation``."""
    cfg = pieces[0].cfg
    i, fs = cfg.identify, cfg.rate_hz
    used = sum(p.used for p in pieces)
    held = min(round(used * i.holdout), pieces[-1].used)
    fitted = used - held
    if fitted < MIN_FIT_SECONDS * fs:
        last = pieces[-1]
        why = (f"the position guard stopped it at t = {last.tripped_at:.2f} s" if last.tripped_at is not None
               else last.run_error or "the run ended early")
        raise IdentifyError(f"too short: {used / fs:.2f} s of excitation recorded ({why}); "
                            f"at least {MIN_FIT_SECONDS / (1 - i.holdout):.2g} s are needed")
    est_parts: list[Excitation] = []
    for n, p in enumerate(pieces):
        length = p.used - (held if n == len(pieces) - 1 else 0)
        if length > 0.5 * fs:
            ex = load_run(p.records, p.cfg, p.start, p.start + length)
            ex.data.use = ~ex.gap
            est_parts.append(ex)
    nominal = nominal_params(cfg)
    est = least_squares([e.data for e in est_parts], nominal)
    last = pieces[-1]
    val_ex = load_run(last.records, last.cfg, last.start + last.used - held, last.start + last.used)
    val = validate_model(est, val_ex.data, nominal) if val_ex.data.y.size > 0.5 * fs else None
    counts_per_rad = drive_scaling(cfg).counts_per_rev_link / TWO_PI
    merged = _merged(est_parts)
    tripped_at = last.tripped_at
    assessment = assess(est, merged, counts_per_rad, tripped_at)
    stopped = [p for p in pieces if p.run_error is not None and p.tripped_at is None]
    for p in stopped:
        assessment.warnings.insert(0, f"an excitation run stopped early, after {p.used / fs:.1f} of "
                                      f"{p.cfg.identify.duration:g} s: {p.run_error}")
    wholes = [load_run(p.records, p.cfg, 0, p.start + p.used) for p in pieces]
    y_all = np.concatenate([w.data.y for w in wholes])
    facts = {"excitation": {"kind": i.excitation, "amplitude_N_m": i.amplitude, "band_Hz": list(i.band),
                            "seconds_planned": i.duration,  # the first run's: the whole budget
                            "seconds_used": used / fs, "seconds_fitted": fitted / fs, "runs": len(pieces),
                            "rate_hz": fs},
             "link_range_rad": [float(np.nanmin(y_all)), float(np.nanmax(y_all))] if y_all.size else [],
             "link_limits_rad": list(i.link_limits), "guard_tripped_at_s": tripped_at,
             "run_error": last.run_error, "missed_samples": sum(e.missing for e in est_parts) + val_ex.missing}
    data = report.summary(cfg, est, assessment, val, facts)
    out.mkdir(parents=True, exist_ok=True)
    report.write(out, data, report.plant_section(cfg, est))
    if val is not None:
        report.plot_validation(val, out / "validation.png")
    w = wholes[-1].data
    report.plot_excitation(np.arange(w.y.size) / fs, w.y, w.qm, w.u, i.link_limits, out / "excitation.png")
    return json.loads(json.dumps(data))


def _merged(parts: list[Excitation]) -> Excitation:
    """One Excitation of the fitted parts, for the data-level checks (lengths, saturation, deflection, speed)."""
    from flexrt.ident.fit import Data

    d = Data(parts[0].data.rate_hz, np.concatenate([p.data.y for p in parts]),
             np.concatenate([p.data.qm for p in parts]), np.concatenate([p.data.u for p in parts]))
    return Excitation(d, np.concatenate([p.gap for p in parts]), parts[0].t0,
                      np.concatenate([p.saturated for p in parts]), sum(p.missing for p in parts))
