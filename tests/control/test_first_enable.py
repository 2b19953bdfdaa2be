"""First enable on a real arm (issue 8, item 5): control starts where the arm is, the torque ramps in, soft limits.

- the reference the law sees is x1d(t) + (y0 - x1d(0)) (1 - b(t / T_r)): it starts at the measured y0, the shift and
  its first four derivatives vanish smoothly, and it is x1d itself (bit for bit) after T_r or when y0 = x1d(0);
- the observer starts at rest at y0, so that an arm found away from x1d(0) gets no torque kick;
- the torque ramp scales the command from 0 to 1 and the observer is fed the scaled torque;
- all of it in the one ControlStep, so that the bench (the real loop and the emulated drive in lockstep) equals the
  offline simulation sample for sample from an arm found off the reference, and the following-error watchdog sees
  the same shifted reference;
- leaving ``supervision.position_limits`` stops safely (torque 0, 0x06, 0x00, NMT pre-operational).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from flexrt.app.bench.report import finish_bench_folder
from flexrt.config import ReferenceConfig, RunConfig, load_config
from flexrt.control.runtime import ControlStep, rest_state
from flexrt.model.build import make_reference, true_params
from flexrt.model.trajectories import RampedReference, SineReference
from flexrt.sim.closed_loop import simulate
from tests.support.benchsim import lockstep_equals_sim, run_lockstep

ROOT = Path(__file__).resolve().parents[2]
STEP_REFERENCE = ReferenceConfig(kind="smooth_step", start=0.0, end=1.0, t0=0.5, rise_time=1.0)
Y0 = 0.8  # [rad] where the arm is found, 0.8 rad from x1d(0) = 0


def _config(y0: float = Y0, ramp_in: float | None = 2.0, torque_ramp: float = 0.0, **supervision: object) -> RunConfig:
    """config/default.yaml with a reference that starts at rest, the true arm at rest at ``y0``."""
    base = load_config(ROOT / "config" / "default.yaml")
    return dataclasses.replace(
        base, plant=dataclasses.replace(base.plant, initial_state=rest_state(true_params(base), y0)),
        reference=dataclasses.replace(STEP_REFERENCE, ramp_in=ramp_in),
        drive=dataclasses.replace(base.drive, torque_ramp=torque_ramp, heartbeat_timeout_ms=60000),
        emulator=dataclasses.replace(base.emulator, clock="sync"),
        hil=dataclasses.replace(base.hil, duration=1.0), realtime=dataclasses.replace(base.realtime, enabled=False),
        supervision=dataclasses.replace(base.supervision, **supervision))


# ---------------------------------------------------------------------------------------------- the shifted reference

def test_the_shift_starts_at_y0_and_vanishes_with_four_derivatives() -> None:
    base = SineReference(2.0, 1.5, 0.1)
    ref = RampedReference(base, -0.7, 0.4)
    r0, b0 = ref(0.0), base(0.0)
    assert r0[0] == pytest.approx(b0[0] - 0.7, abs=1e-15) and r0[1:] == pytest.approx(b0[1:], abs=1e-12)
    t_end = 0.4 * (1 - 1e-12)  # continuous at the end: the shift and its derivatives -> 0 as t -> T_r
    assert ref(t_end) == pytest.approx(base(t_end), abs=1e-4)
    for t in (0.4, 0.5, 3.0):
        assert ref(t) == base(t)  # after the ramp: the reference itself, bit for bit
    # each derivative is the time derivative of the one before (central differences)
    h = 1e-6
    for t in (0.05, 0.13, 0.2, 0.31):
        lo, hi, mid = ref(t - h), ref(t + h), ref(t)
        for n in range(4):
            assert (hi[n] - lo[n]) / (2 * h) == pytest.approx(mid[n + 1], rel=1e-5, abs=1e-3 * 10**n)


def test_make_reference_is_the_configured_one_unless_the_arm_is_elsewhere() -> None:
    cfg = _config()
    assert make_reference(cfg) == make_reference(cfg, 0.0)  # y0 = x1d(0): no ramp at all (same object kind)
    assert not isinstance(make_reference(cfg, 0.0), RampedReference)
    assert make_reference(cfg, Y0)(0.0)[0] == Y0
    off = dataclasses.replace(cfg, reference=dataclasses.replace(cfg.reference, ramp_in=None))
    assert make_reference(off, Y0)(0.0)[0] == 0.0  # ramp_in null: the reference as configured


def test_an_arm_found_away_from_the_reference_gets_no_torque_kick() -> None:
    """At rest 0.8 rad from x1d(0): jumping to x1d(0) saturates the drive (1 N m); the ramp-in holds the arm (its
    gravity torque, ~0.03 N m) and tracks within a few mrad of the shifted reference."""
    jump = simulate(_config(ramp_in=None), "design_a", duration=3.0)
    ramp = simulate(_config(), "design_a", duration=3.0)
    assert np.abs(jump["u"][:100]).max() == pytest.approx(1.0)
    assert np.abs(ramp["u"][:100]).max() < 0.1
    assert ramp["r"][0] == ramp["y"][0] == pytest.approx(Y0, abs=1e-4)
    assert np.abs(ramp["y"] - ramp["r"]).max() < 0.01
    # the observer started at rest at y0: its estimate of the motor angle is the spring's static deflection
    assert ramp["xh3"][0] == pytest.approx(rest_state(ControlStep(_config(), "design_a", True).params, ramp["y"][0])[2])


# ---------------------------------------------------------------------------------------------- the torque ramp

def test_the_torque_ramp_scales_the_command_and_the_observer_is_fed_it() -> None:
    cfg = _config(torque_ramp=0.2)
    tr = simulate(cfg, "design_a", duration=1.0)
    k = np.arange(tr.n)
    u, u_max = tr["u"], cfg.drive.max_torque_permille / 1000.0
    assert u[0] == 0.0
    assert (np.abs(u[:200]) <= np.minimum(1.0, k[:200] * cfg.period / 0.2) * u_max + 1e-3).all()
    # the observer is fed the torque the drive applies (the scaled one), not the law's
    step = ControlStep(cfg, "design_a", True)
    step.reset(Y0)
    for n in range(21):
        u_n = step(n, Y0 + 0.01 * (n > 0))  # the arm 10 mrad off: the law asks for torque
        assert step.u_prev == u_n  # what the observer is fed over the next period (delay-aware)
    assert 0.0 < abs(u_n) <= 0.1 * step.u_max + 0.5e-3 < abs(step.u_law)  # 20 ms into a 0.2 s ramp: a tenth


def test_without_the_torque_ramp_the_figures_configs_are_unchanged() -> None:
    """The default (0: off) leaves the step as it was: default.yaml's first commands are its unramped ones."""
    base = load_config(ROOT / "config" / "default.yaml")
    assert base.drive.torque_ramp == 0.0 and base.reference.ramp_in == 2.0
    on = dataclasses.replace(base, drive=dataclasses.replace(base.drive, torque_ramp=0.05))
    assert simulate(base, "design_a", duration=0.01)["u"][5] != simulate(on, "design_a", duration=0.01)["u"][5]


def test_the_drive_profiles_turn_the_torque_ramp_on(tmp_path: Path) -> None:
    for name in ("maxon-epos4", "elmo-gold", "nanotec-c5e"):
        extra = "\n  torque_constant: 0.1" if name == "nanotec-c5e" else ""
        path = tmp_path / f"{name}.yaml"
        path.write_text(f"controllers: {{c: {{kind: cfb_paper, observer: {{design: {{radius: 400.0}}}}}}}}\n"
                        f"drive:\n  profile: {ROOT / 'config' / 'drives' / name}.yaml{extra}\n")
        assert load_config(path).drive.torque_ramp > 0.0


# ---------------------------------------------------------------------------------------------- on the bus

def test_bench_from_an_arm_off_the_reference_equals_the_offline_simulation(tmp_path: Path) -> None:
    """The real loop and the emulated drive in lockstep, the arm found at 0.8 rad: the loop starts its step from the
    first sample (bench = simulation, sample for sample) and its following-error watchdog (0.5 rad) watches the same
    shifted reference (against x1d it would stop the run at once)."""
    cfg = _config(torque_ramp=0.1)
    records, plant, _, _, sim = lockstep_equals_sim(cfg, tmp_path, 1000)
    assert sim["y"][0] == pytest.approx(Y0, abs=1e-4)
    # the run folder's comparison tracks the same shifted reference on both sides
    cmp = finish_bench_folder(cfg, tmp_path, records, plant, cfg.hil.duration, plots_on=False)
    assert cmp["identical"] is True and cmp["rms_e1_relative_difference"] == 0.0


def test_leaving_the_position_limits_stops_safely(tmp_path: Path) -> None:
    """The reference climbs from 0.8 towards 1.0 rad (from t = 0.5 s); the soft limit at 0.9 rad stops the run the
    first sample beyond it: no command after it, then torque 0 with 0x06 and 0x00."""
    cfg = _config(position_limits=(-0.5, 0.9))
    cfg = dataclasses.replace(cfg, reference=dataclasses.replace(cfg.reference, start=Y0, rise_time=0.3))
    records, _ = run_lockstep(cfg, tmp_path, stop=r"^link angle \+0\.90\d rad at t = 0\.\d{3} s outside "
                                                  r"supervision.position_limits \[-0\.5, 0\.9\] rad$")
    rec = np.load(records)
    ctl = np.flatnonzero(rec["k"] >= 0)
    y = rec["y"][ctl]
    assert y[-1] > 0.9 and (y[:-1] <= 0.9).all()
    after = slice(ctl[-1] + 1, None)  # the stop sequence: torque 0, the drive disabled
    assert (rec["u"][after] == 0.0).all() and rec["controlword"][after][-1] == 0x00


def test_an_arm_found_outside_the_limits_gets_no_torque(tmp_path: Path) -> None:
    cfg = _config(position_limits=(-0.5, 0.5))
    records, _ = run_lockstep(cfg, tmp_path, stop=r"^link angle \+0\.800 rad at t = 0\.000 s outside")
    rec = np.load(records)
    assert (rec["u"][np.isfinite(rec["u"])] == 0.0).all()  # not one command but 0, from enabling to the stop
    assert math.isclose(rec["y"][np.isfinite(rec["y"])][-1], Y0, abs_tol=1e-4)
