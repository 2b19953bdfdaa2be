"""What an identification can vouch for: each parameter's confidence, and why the data cannot identify one.

A parameter is **identified** when its relative standard deviation (jackknife, :mod:`flexrt.ident.fit`) is within
:data:`CONFIDENT` and its value is physical (positive); otherwise it is **low confidence**, with the reason. The
data-level checks say why, in one line each: too short, saturated, samples missing, the excitation stopped by the
guard, the arm or the joint barely moving, an ill-conditioned fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexrt.ident.data import Excitation
from flexrt.ident.fit import PARAMS, Estimate

# relative standard deviation up to which a parameter counts as identified: two of them within the accuracy the
# commissioning needs (3 % for the mechanics, 25 % for the friction)
CONFIDENT = {"I": 0.015, "J": 0.015, "K": 0.015, "MgL": 0.015, "a1": 0.12, "a2": 0.12}
MIN_SECONDS = 4.0  # of estimation data
MAX_SATURATED = 0.01  # fraction of samples at the drive's torque limit
MAX_MISSING = 0.05  # fraction of samples without both angles
MIN_DEFLECTION_COUNTS = 20.0  # rms joint deflection, in link encoder counts
MIN_MOTOR_SPEED = 0.5  # [rad/s] 90th percentile of |q2'|: the friction curve needs the motor moving
MAX_CONDITION = 1e3


@dataclass
class Assessment:
    confidence: dict[str, str]  # "identified" | "low"
    reasons: dict[str, str]  # parameter -> why low (absent when identified)
    warnings: list[str]  # data-level

    @property
    def identified(self) -> bool:
        return all(c == "identified" for c in self.confidence.values())


def assess(est: Estimate, ex: Excitation, counts_per_rad: float, tripped_at: float | None) -> Assessment:
    """The confidence of each parameter of ``est`` fitted on ``ex``; ``counts_per_rad`` of the link encoder;
    ``tripped_at``: control time [s] the position guard stopped the excitation (None: it did not)."""
    d = ex.data
    n = d.y.size
    warnings: list[str] = []
    seconds = n / d.rate_hz
    if seconds < MIN_SECONDS:
        warnings.append(f"too short: {seconds:.1f} s of excitation data to fit (at least {MIN_SECONDS:g} s)")
    if tripped_at is not None:
        warnings.append(f"the position guard stopped the excitation at t = {tripped_at:.2f} s: the link neared "
                        "identify.link_limits (lower identify.amplitude, or widen the limits)")
    sat = float(np.mean(ex.saturated)) if n else 0.0
    if sat > MAX_SATURATED:
        warnings.append(f"saturated: the torque was at the drive's limit in {100 * sat:.1f} % of the samples "
                        "(the model is fitted to what the drive applied, but the excitation was clipped)")
    miss = ex.missing / max(1, n)
    if miss > MAX_MISSING:
        warnings.append(f"{100 * miss:.1f} % of the samples missed (interpolated, kept out of the fit)")
    defl = float(np.sqrt(np.mean((d.y - d.qm - np.mean(d.y - d.qm)) ** 2))) * counts_per_rad if n else 0.0
    if defl < MIN_DEFLECTION_COUNTS:
        warnings.append(f"weak excitation: the joint deflected {defl:.1f} encoder counts rms (K and I need "
                        f"{MIN_DEFLECTION_COUNTS:g} or more): raise identify.amplitude or its band")
    speed = float(np.percentile(np.abs(np.gradient(d.qm) * d.rate_hz), 90)) if n > 1 else 0.0
    if speed < MIN_MOTOR_SPEED:
        warnings.append(f"weak excitation: the motor's 90th-percentile speed is {speed:.2f} rad/s (friction needs "
                        f"{MIN_MOTOR_SPEED:g} or more)")
    if est.condition > MAX_CONDITION:
        warnings.append(f"ill-conditioned fit (condition number {est.condition:.3g}): the columns are nearly "
                        "dependent, parameters trade off against each other")
    confidence: dict[str, str] = {}
    reasons: dict[str, str] = {}
    for name in PARAMS:
        value, rel = est.values[name], est.relative_std(name)
        if not value > 0.0:
            reasons[name] = f"not physical ({value:.3g})"
        elif rel > CONFIDENT[name]:
            reasons[name] = f"relative std {100 * rel:.2g} % > {100 * CONFIDENT[name]:g} %"
        confidence[name] = "low" if name in reasons else "identified"
    return Assessment(confidence, reasons, warnings)
