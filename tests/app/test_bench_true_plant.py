"""The emulated drive plays the configured true plant as the offline simulation does: with ``plant.torque_gain``,
``delay_periods``, ``drive_train``, ``link_mode`` and ``encoder_noise`` the lockstep bench's control rows equal
simulate() sample for sample; the bench trace carries the modes' states; a delay no drive can play is refused."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from emulator.drive import DriveNode
from flexrt.app.bench.report import bench_trace, finish_bench_folder
from flexrt.config import RunConfig, load_config
from flexrt.errors import ConfigError
from flexrt.sim.closed_loop import simulate
from tests.support.benchsim import lockstep_equals_sim, sync_bench
from tests.support.trueplant import DRIVE_TRAIN, EVERYTHING, SINGLE

OPTIONS: dict[str, dict[str, object]] = {**SINGLE, "combination": EVERYTHING}


def _bench(root: Path, duration: float = 0.5, **plant: object) -> RunConfig:
    base = sync_bench(load_config(root / "config" / "default.yaml"), duration, "design_a")
    return dataclasses.replace(base, plant=dataclasses.replace(base.plant, **plant),
                               metrics=dataclasses.replace(base.metrics, window=(0.0, duration)))


@pytest.fixture(scope="module")
def default_sim(root: Path) -> object:
    cfg = _bench(root)
    return simulate(cfg, "design_a", duration=cfg.hil.duration)


@pytest.mark.parametrize("option", list(OPTIONS))
def test_the_bench_plays_the_true_plant_as_the_simulation_does(root: Path, tmp_path: Path, default_sim,
                                                               option: str) -> None:
    """Link angle and torque of every control row equal simulate()'s bit for bit, and differ from the default
    plant's (the option acts on the bench, it is no no-op). The encoder noise: the master's first control cycle
    resets the step from sample 0's noisy reading, and so does the simulation (flexrt.sim.closed_loop.start_reading).
    """
    cfg = _bench(root, **OPTIONS[option])
    run = lockstep_equals_sim(cfg, tmp_path)
    assert run.ctl.sum() == 500 and not run.sim.diverged
    assert not np.array_equal(run.sim["u"], default_sim["u"])
    p = np.load(run.plant)
    released = np.isfinite(p["t"])
    np.testing.assert_array_equal(p["x"][released][:500, 0], run.sim["q1"])  # the plant's truth, not only the reads


def test_a_bench_trace_builds_with_a_drive_train_mode(root: Path, tmp_path: Path) -> None:
    """The plant record carries the modes' states beside x: the bench trace's true lumped disturbance (which needs
    the whole 6-state x) is the simulation's to the bit, and the run folder says identical."""
    cfg = _bench(root, drive_train=DRIVE_TRAIN)
    run = lockstep_equals_sim(cfg, tmp_path)
    p = np.load(run.plant)
    released = np.isfinite(p["t"])
    assert p["modes"].shape[1] == 4 and np.isfinite(p["modes"][released][:, :2]).all()
    assert np.isnan(p["modes"][:, 2:]).all()  # no link mode
    tr = bench_trace(cfg, "design_a", run.records, run.plant)
    for f in ("q1", "dq1", "q2", "dq2", "d_lumped"):
        np.testing.assert_array_equal(tr[f], run.sim[f], err_msg=f)
    cmp = finish_bench_folder(cfg, tmp_path, run.records, run.plant, cfg.hil.duration, plots_on=False)
    assert cmp["identical"] is True and cmp["rms_e1_relative_difference"] == 0.0
    assert (tmp_path / "metrics.json").exists()
    # a plant record written before the modes' field: the trace still builds, each mode at rest on its inertia
    old = tmp_path / "old-plant.npz"
    np.savez(old, **{k: p[k] for k in p.files if k != "modes"})
    approx = bench_trace(cfg, "design_a", run.records, old)
    assert np.isfinite(approx["d_lumped"]).all()
    np.testing.assert_array_equal(approx["q1"], run.sim["q1"])


def test_the_drive_refuses_a_delay_shorter_than_its_own(root: Path) -> None:
    cfg = _bench(root, delay_periods=0.5)
    bus = can.Bus(interface="virtual", channel="true-plant-refused")
    try:
        with pytest.raises(ConfigError, match=r"^plant\.delay_periods: the emulated drive applies a torque one period"):
            DriveNode(cfg, bus)
    finally:
        bus.shutdown()


def test_flexrt_hil_refuses_a_delay_below_one_period_in_one_line(root: Path, tmp_path: Path) -> None:
    """Refused at load, before any bus or process: one stderr line naming the key, exit 2, no traceback, no folder
    (it used to start the bench and report the emulator process's death, exit 6)."""
    (tmp_path / "default.yaml").write_text((root / "config" / "default.yaml").read_text())
    (tmp_path / "short.yaml").write_text("extends: default.yaml\nplant: {delay_periods: 0.5}\n")
    before = set(tmp_path.iterdir())
    r = subprocess.run([sys.executable, "-m", "flexrt", "hil", "short.yaml", "--out", "out"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=10.0,
                       env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and r.stdout == "", (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and len(lines) == 1, r.stderr
    assert lines[0].startswith("flexrt hil: plant.delay_periods: ") and "0.5 periods" in lines[0], lines[0]
    assert set(tmp_path.iterdir()) == before
