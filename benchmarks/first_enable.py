"""First enable on a real arm (docs/design.md, "First enable"): what the reference ramp-in and the torque ramp do.

    python benchmarks/first_enable.py

Offline (``flexrt sim``'s simulation, which the bench equals sample for sample), design A of config/default.yaml:

1. the arm found at rest 0.8 rad away from x1d(0) = 0 on a smooth step that starts at rest (0 -> 1 rad from 0.5 s):
   the jump to x1d(0) (``reference.ramp_in: null``) against the ramp-in (2 s), with and without a 0.2 s torque ramp;
2. the torque ramp's cost on the shipped sine reference (2 pi rad/s at t = 0) from x1d(0): the largest following
   error for each ramp time, against the 0.5 rad default of ``supervision.max_following_error``.
Also the cost of the shifted reference per call (a 1 kHz step calls it once per sample, during the ramp only).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexrt.config import ReferenceConfig, RunConfig, load_config  # noqa: E402
from flexrt.control.runtime import rest_state  # noqa: E402
from flexrt.model.build import make_reference, true_params  # noqa: E402
from flexrt.sim.closed_loop import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEP = ReferenceConfig(kind="smooth_step", start=0.0, end=1.0, t0=0.5, rise_time=1.0)


def config(base: RunConfig, y0: float, reference: ReferenceConfig, ramp_in: float | None,
           torque_ramp: float) -> RunConfig:
    return dataclasses.replace(
        base, plant=dataclasses.replace(base.plant, initial_state=rest_state(true_params(base), y0)),
        reference=dataclasses.replace(reference, ramp_in=ramp_in),
        drive=dataclasses.replace(base.drive, torque_ramp=torque_ramp))


def main() -> None:
    base = load_config(ROOT / "config" / "default.yaml")
    print("arm at rest at 0.8 rad, smooth-step reference from 0 (design A, 3 s):")
    print(f"  {'reference':<10} {'torque ramp':>11} {'max|u| 0-0.1 s':>15} {'max|y - r|':>11}")
    for ramp_in in (None, 2.0):
        for torque_ramp in (0.0, 0.2):
            tr = simulate(config(base, 0.8, STEP, ramp_in, torque_ramp), "design_a", duration=3.0)
            label = "jump" if ramp_in is None else f"ramp {ramp_in:g} s"
            print(f"  {label:<10} {torque_ramp:>9g} s {np.abs(tr['u'][:100]).max():>13.3f} N m "
                  f"{1e3 * np.abs(tr['y'] - tr['r']).max():>7.1f} mrad")
    print("sine reference (2 pi sin t) from x1d(0) = 0: largest following error by torque ramp (watchdog 0.5 rad):")
    for torque_ramp in (0.0, 0.05, 0.1, 0.2):
        tr = simulate(config(base, 0.0, base.reference, 2.0, torque_ramp), "design_a", duration=2.0)
        print(f"  torque ramp {torque_ramp:>4g} s: {np.abs(tr['y'] - tr['r']).max():.3f} rad")
    cfg = config(base, 0.8, base.reference, 2.0, 0.0)
    for label, ref in (("sine reference", make_reference(cfg)), ("shifted, during the ramp", make_reference(cfg, 0.8))):
        n = 20000
        t0 = time.perf_counter()
        for k in range(n):
            ref(k * 1e-4)
        print(f"{label}: {1e6 * (time.perf_counter() - t0) / n:.1f} us per call")


if __name__ == "__main__":
    main()
