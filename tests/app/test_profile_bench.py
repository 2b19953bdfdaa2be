"""Each shipped CST drive profile on the bench: ``default.yaml`` with ``drive.profile`` (the config that
``benchmarks/profile_bench.py`` builds). In lockstep, without a host, each profile's bench equals the offline
simulation sample for sample; and two short ``flexrt hil`` runs in a row against the emulator playing the drive's
published file both complete and track like the offline simulation, loosely (the 10 s figures are the
benchmark's). The probe of the same files is ``tests/app/test_probe.py``'s.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import flexrt.app.bench.hil as hil
from benchmarks.profile_bench import FILES, NO_PROFILE, PROFILES, make_config
from flexrt.config import RunConfig, load_config
from tests.support.benchsim import lockstep_equals_sim
from tests.support.config import real_drive

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

CST_PROFILES = [name for name in PROFILES if name not in NO_PROFILE]
LOCKSTEP = 1.0  # [s] of control in lockstep (the start-up transient, the torque's peak)
ATTEMPTS = 3
DURATION = 4.0  # [s] of control: the comparison's window is metrics.window [2, 10] cut to it, ~[2, 4]


@pytest.mark.parametrize("name", PROFILES)
def test_the_bench_config_names_the_profile_and_what_its_user_supplies(tmp_path: Path, name: str) -> None:
    real_drive(FILES[name])  # the user's file, here the published one (skipped where missing)
    cfg = load_config(make_config(name, tmp_path, []))
    assert cfg.drive.eds is not None and Path(cfg.drive.eds).is_file()
    if name in NO_PROFILE:
        assert cfg.drive.profile is None
        return
    assert cfg.drive.profile is not None and cfg.drive.torque_ramp > 0.0  # the profile's first-enable ramp
    if cfg.drive.torque_scale == "rated_current":  # the Nanotec: rated current x kt is the rated torque
        assert cfg.drive.torque_constant is not None
        assert round(cfg.drive.rated_torque_mNm / cfg.drive.torque_constant) * cfg.drive.torque_constant == \
            pytest.approx(cfg.drive.rated_torque_mNm)


@pytest.mark.parametrize("name", CST_PROFILES)
def test_each_profile_in_lockstep_equals_the_offline_simulation(tmp_path: Path, name: str) -> None:
    """The bench config of the profile (its file, link object, torque scale, peak current, torque ramp), bring-up
    and the loop in lockstep with the emulated drive: sample for sample the offline simulation of the same config,
    so the drive's scales as the profile has them are the ones the simulation models (no host in the way)."""
    real_drive(FILES[name])
    base = load_config(make_config(name, tmp_path, []))
    # as test_drives_eds's lockstep runs: the plant on the SYNC grid, and a consumer heartbeat timeout that the fake
    # clock's bring-up does not trip
    cfg = dataclasses.replace(base, drive=dataclasses.replace(base.drive, heartbeat_timeout_ms=60000),
                              emulator=dataclasses.replace(base.emulator, clock="sync"),
                              hil=dataclasses.replace(base.hil, duration=LOCKSTEP),
                              realtime=dataclasses.replace(base.realtime, enabled=False))
    sim = lockstep_equals_sim(cfg, tmp_path).sim  # all of hil.duration = LOCKSTEP
    assert np.abs(sim["u"]).max() > 0.5  # the start-up peak: well inside the profile's torque limits


def _check(res: hil.HilResult, rate_hz: float) -> str | None:
    """Why this run fails the test, or None: both processes exit 0, the run completed, and it tracked like offline.
    The bench is the simulation but for the host's timing (the lockstep test above, without a host: equal); missed
    samples on a loaded host cost up to +40 % over 10 s (profile_bench.py) and more over this 2 s window, so the bound
    is test_hil_real_time_run's, generous: a wrong torque scale or a torque cap is far outside it (or a
    following-error stop)."""
    t, cmp = res.timing or {}, res.summary or {}
    if res.exit_codes != {"emulator": 0, "controller": 0} or not t.get("completed"):
        return f"exit codes {res.exit_codes}: {res.controller_error}"
    if t["cycles"] + t["skipped_periods"] != DURATION * rate_hz:
        return f"{t['cycles']} cycles + {t['skipped_periods']} skipped periods"
    if not cmp or cmp["window"][1] - cmp["window"][0] < 1.9:
        return f"comparison {cmp}"
    if abs(cmp["rms_e1_relative_difference"]) > 1.0 or cmp["rms_e1_bench"] > 0.03:
        return f"RMS e1 bench {cmp['rms_e1_bench']:.4f} rad, offline {cmp['rms_e1_offline']:.4f} rad"
    return None


def _run(cfg: RunConfig, path: Path, out: Path) -> str | None:
    """One bench and :func:`_check`; a failing run is repeated (up to :data:`ATTEMPTS` in all) only if a host stall
    disturbed it (a stop flexrt named a host stall, or any missed sample or skipped period); on this shared VM, with
    other benches running, stalls of 30-280 ms came every few seconds."""
    why = None
    for attempt in range(ATTEMPTS):
        res = hil.run_hil(cfg, path, out / f"attempt{attempt + 1}", duration=DURATION, log=lambda s: None,
                          echo_children=False)
        why = _check(res, cfg.rate_hz)
        t = res.timing or {}
        disturbed = "host stall" in (res.controller_error or "") or t.get("missed", 0) + t.get("skipped_periods", 0)
        if why is None or not disturbed:
            return why
    return why


@pytest.mark.parametrize("name", CST_PROFILES)
def test_each_profile_runs_twice_in_a_row_and_tracks_like_offline(tmp_path: Path, name: str) -> None:
    real_drive(FILES[name])  # the user's file, here the published one (skipped where missing)
    path = make_config(name, tmp_path, [])
    base = load_config(path)
    # real time on the wall clock, as flexrt hil runs it (and test_hil_real_time_run: a stall of this shared VM past
    # 20 periods would end a run by the drive's watchdog, which has its own exact tests, so the drive waits 200).
    # Not slow motion on the SYNC grid: there a handful of missed samples left the arm 10-40 mrad off for seconds.
    # Tested here: bring-up right after a run, and the profile's scales on the bench
    cfg = dataclasses.replace(base, drive=dataclasses.replace(base.drive, heartbeat_timeout_ms=1000),
                              emulator=dataclasses.replace(base.emulator, sync_timeout_periods=200))
    for run in ("run1", "run2"):  # the second right after the first: the drive as the first run left it
        why = _run(cfg, path, tmp_path / run)
        assert why is None, (run, why)
