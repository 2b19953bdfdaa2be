"""Each shipped CST drive profile on the bench: ``default.yaml`` with ``drive.profile`` (the config that
``benchmarks/profile_bench.py`` builds), two short ``flexrt hil`` runs in a row against the emulator playing the
drive's published file. Both complete, and each tracks like the offline simulation of the same config, loosely
(the benchmark measures within a few %; a loaded host costs more). The probe of the same files is
``tests/app/test_probe.py``'s.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import flexrt.app.hil as hil
from benchmarks.profile_bench import NO_PROFILE, PROFILES, make_config
from flexrt.config import load_config

CST_PROFILES = [name for name in PROFILES if name not in NO_PROFILE]
DURATION = 4.0  # [s] of control: the comparison's window is metrics.window [2, 10] cut to it, ~[2, 4]


@pytest.mark.parametrize("name", PROFILES)
def test_the_bench_config_names_the_profile_and_what_its_user_supplies(tmp_path: Path, name: str) -> None:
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


@pytest.mark.realtime
@pytest.mark.parametrize("name", CST_PROFILES)
def test_each_profile_runs_twice_in_a_row_and_tracks_like_offline(tmp_path: Path, name: str) -> None:
    path = make_config(name, tmp_path, [])
    base = load_config(path)
    # as in test_hil_real_time_run: a stall of this shared VM past 20 periods would end a run by the drive's
    # watchdog (which has its own exact tests); here what is tested is bring-up after a run, and tracking
    cfg = dataclasses.replace(base, drive=dataclasses.replace(base.drive, heartbeat_timeout_ms=1000),
                              emulator=dataclasses.replace(base.emulator, sync_timeout_periods=200),
                              hil=dataclasses.replace(base.hil, max_missed=200))
    for run in ("run1", "run2"):  # the second right after the first: the drive as the first run left it
        res = hil.run_hil(cfg, path, tmp_path / run, duration=DURATION, log=lambda s: None, echo_children=False)
        t = res.timing or {}
        assert res.exit_codes == {"emulator": 0, "controller": 0}, (run, res.controller_error)
        assert t["completed"] and t["cycles"] + t["skipped_periods"] == DURATION * cfg.rate_hz, run
        assert t["missed_fraction"] <= 0.10, run
        cmp = res.summary
        assert cmp is not None and cmp["window"][1] - cmp["window"][0] > 1.9, run
        # measured (profile_bench.py, 10 s): -2.5 to +3.5 %; one second of window on a loaded host: generous
        assert abs(cmp["rms_e1_relative_difference"]) <= 0.3, (run, cmp)
        assert cmp["rms_e1_bench"] < 0.01, (run, cmp)
