"""The identification's excitation step against the model's plant offline: the drive's timing (the command of
sample k acts from t_{k+1}), both encoders and the torque quantised as the drive does. For the fit's unit tests;
the bench tests run the same step over the bus against the emulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexrt.config import RunConfig
from flexrt.ident.excitestep import ExcitationStep, controller_view, identification_config, run_duration
from flexrt.model.build import drive_scaling, make_plant


def excite_offline(cfg: RunConfig, records: Path) -> ExcitationStep:
    """Run the excitation of ``cfg`` on its true plant; write ``records`` with the fields the fit reads."""
    cfg = identification_config(cfg)
    plant, scaling = make_plant(cfg), drive_scaling(cfg)
    step = ExcitationStep(controller_view(cfg))
    n = round(run_duration(cfg) * cfg.rate_hz)
    x, held = tuple(cfg.plant.initial_state), 0.0
    y, qm, u = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    step.reset(scaling.quantise_link(x[0]))
    for k in range(n):
        y[k] = scaling.quantise_link(x[0])
        qm[k] = scaling.motor_rad(scaling.motor_counts(x[2]))
        u[k] = step(k, y[k])
        if step.diverged():
            y[k] = qm[k] = u[k] = np.nan
            n = k
            break
        x = plant.advance(x, k * cfg.period, held, cfg.period)
        held = scaling.quantise_torque(u[k])
    np.savez(records, k=np.arange(n), y=y[:n], q1=qm[:n], u=u[:n])
    return step
