"""What ``flexrt check`` reports of a controller's margins: at the nominal plant, the configured true plant and
the worst +/-15 % corner, the +/-30 % corners, and R1-R5 of the config's ``margins:`` section.

The configured true plant's departures (``plant.torque_gain``, ``plant.delay_periods``, its modes) apply at each
plant: they describe the arm. The worst corner is the one of the largest closed-loop radius; the least-damped
mode over the corners is reported beside it (it may lie at another corner).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.model.build import nominal_params, true_params
from flexrt.sim.linearloop import linear_controller, linear_loop
from flexrt.sim.margins import margins, modes, radius
from flexrt.sim.robustness import requirements
from flexrt.sim.trial import PARAMS, corner_factors, run_trial

SPREAD = 0.15
WIDE_SPREAD = 0.30


def controller_margins(cfg: RunConfig, name: str) -> dict[str, Any]:
    """The ``margins`` entry of check's report for controller ``name``."""
    ctrl = linear_controller(cfg, name)
    gain = cfg.plant.torque_gain
    delay = float(cfg.plant.delay_periods if cfg.plant.delay_periods is not None else cfg.sensing.delay_periods)
    nominal = nominal_params(cfg)
    corners = corner_factors(SPREAD)
    loops = [linear_loop(cfg, name, nominal.perturbed(*c), ctrl) for c in corners]
    mats = [loop.matrix(gain, delay) for loop in loops]
    radii = [radius(M) for M in mats]
    worst = int(np.argmax(radii))
    least = [(modes(M, cfg.period)[0], c) for M, c in zip(mats, corners, strict=True)]
    mode, at = min(least, key=lambda t: t[0].damping)
    wide = [radius(linear_loop(cfg, name, nominal.perturbed(*c), ctrl).matrix(gain, delay))
            for c in corner_factors(WIDE_SPREAD)]
    req = requirements(cfg, name, ctrl=ctrl)
    return {"margins": {
        "nominal": margins(linear_loop(cfg, name, nominal, ctrl), gain, delay),
        "true": margins(linear_loop(cfg, name, true_params(cfg), ctrl), gain, delay),
        "worst_corner": {**margins(loops[worst], gain, delay), "corner": _corner(corners[worst])},
        "least_damped_corner": {"frequency_hz": mode.frequency_hz, "damping": mode.damping, "corner": _corner(at)},
        "wide_corners_stable": [int(sum(r < 1.0 for r in wide)), len(wide)],
        "true_gain": gain, "true_delay": delay,
    }, "requirements": [r.as_dict() for r in req],
        "require_margins": cfg.controllers[name].require_margins,
        "meets_requirements": all(r.met for r in req)}


def _corner(c: Any) -> dict[str, float]:
    return {k: float(v) for k, v in zip(PARAMS, c, strict=True)}


def simulated(cfg: RunConfig, name: str) -> dict[str, Any]:
    """The nonlinear cross-check: the true plant and the 16 +/-15 % corners simulated (friction, quantisation and
    CAN timing, the tuning trial's compiled batch), each judged stable or not by :mod:`flexrt.sim.instability`
    (a bounded limit cycle is unstable); the true plant's reason when it is not."""
    tr = run_trial(cfg, name, spread=SPREAD)
    bad = tr.unstable
    return {"true_stable": not bool(bad[0]), "true_reason": tr.verdict.reason(0),
            "corners_stable": [int((~bad[1:]).sum()), int(bad.size - 1)],
            "true_rms_e1": float(tr.rms_e1[0]), "duration": cfg.duration}
