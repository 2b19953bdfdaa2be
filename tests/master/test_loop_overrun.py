"""Overruns with the real step and the emulated drive on its wall clock: the loop skips periods (no SYNC, no
catch-up) and the control survives it, because the step coasts under the torque the drive really held."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flexrt.config import RunConfig, load_config
from flexrt.model.build import make_reference
from tests.support.benchsim import run_lockstep

STALL_AT = 600  # timer wait number (~0.6 s into control, while the link moves at ~5 rad/s)


def wall_clock_config(root: Path) -> RunConfig:
    base = load_config(root / "config" / "default.yaml")
    return dataclasses.replace(
        base,
        drive=dataclasses.replace(base.drive, heartbeat_timeout_ms=60000),
        emulator=dataclasses.replace(base.emulator, clock="wall"),
        hil=dataclasses.replace(base.hil, duration=1.2), realtime=dataclasses.replace(base.realtime, enabled=False),
    )


def tracking(cfg: RunConfig, records: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rec = np.load(records)
    ctl = (rec["k"] >= 0) & np.isfinite(rec["y"])
    k = rec["k"][ctl]
    ref = make_reference(cfg)
    e1 = rec["y"][ctl] - np.array([ref(kk * cfg.period)[0] for kk in k])
    return k, e1, rec["u"][ctl]


@pytest.mark.parametrize("lost", [3, 10])
def test_control_survives_skipped_periods(root: Path, tmp_path: Path, lost: int) -> None:
    cfg = wall_clock_config(root)
    calm_dir, stall_dir = tmp_path / "calm", tmp_path / "stall"
    calm_dir.mkdir()
    stall_dir.mkdir()
    k0, e0, _ = tracking(cfg, run_lockstep(cfg, calm_dir)[0])
    k, e1, u = tracking(cfg, run_lockstep(cfg, stall_dir, stalls={STALL_AT: lost})[0])
    gap = int(np.flatnonzero(np.diff(k) > 1)[0])
    assert k[gap + 1] - k[gap] == lost + 1
    after = slice(gap + 1, gap + 301)
    calm_max = np.abs(e0[k0 > 200]).max()
    # the plant ran open loop under the held torque for `lost` periods; the controller takes it back without
    # saturating and without a transient beyond a few times its normal error
    print(f"lost {lost}: max |e1| calm {calm_max * 1e3:.2f} mrad, after the gap {np.abs(e1[after]).max() * 1e3:.2f}"
          f" mrad, max |u| after {np.abs(u[after]).max():.3f} N m")
    assert np.abs(u[after]).max() < 0.5 * cfg.drive.max_torque_permille / 1000 * cfg.drive.rated_torque_mNm / 1000
    assert np.abs(e1[after]).max() < 3 * calm_max
    # and it is back to its normal tracking 0.3 s later
    assert np.abs(e1[gap + 301:]).max() < 1.5 * calm_max
