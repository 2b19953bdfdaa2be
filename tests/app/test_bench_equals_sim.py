"""In the emulator's `sync` clock mode the bench equals the offline simulation sample for sample.

The real control loop, the real ControlStep and the real emulated drive, stepped in lockstep on the virtual bus
(injected clock, no sleeps): same quantisation, same delay, same arithmetic.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from flexrt.app.bench.report import finish_bench_folder
from flexrt.config import load_config
from flexrt.model.build import drive_scaling
from tests.support.benchsim import lockstep_equals_sim, run_lockstep, sync_bench


@pytest.mark.parametrize("layout", ["standard", "compact"])
def test_sync_mode_bench_equals_offline_simulation(root: Path, tmp_path: Path, layout: str) -> None:
    base = sync_bench(load_config(root / "config" / "default.yaml"), 1.5, "design_a", pdo_layout=layout)
    cfg = dataclasses.replace(base, metrics=dataclasses.replace(base.metrics, window=(0.5, 1.5)))
    n = 1500
    records, plant, _, _, sim = lockstep_equals_sim(cfg, tmp_path, n)
    p = np.load(plant)
    released = np.isfinite(p["t"])
    np.testing.assert_array_equal(p["x"][released][:n, 0], sim["q1"])
    # the run folder's comparison says so too
    cmp = finish_bench_folder(cfg, tmp_path, records, plant, cfg.hil.duration, plots_on=False)
    assert cmp["identical"] is True and cmp["rms_e1_relative_difference"] == 0.0


@pytest.mark.parametrize("stalls", [{121: 1}, {600: 3}])
def test_sync_mode_bench_with_skipped_periods_stays_on_the_controllers_time(root: Path, tmp_path: Path,
                                                                           stalls: dict[int, int]) -> None:
    """An overrun skips periods (no SYNC for them). The sync-clock plant moves on by the periods that passed on
    the master's grid, as the controller coasts through them: plant time stays k T for every control sample, and
    tracking stays that of the offline simulation (one lost period used to leave the plant a period behind the
    controller for the rest of the run: +50 % RMS e1)."""
    cfg = sync_bench(load_config(root / "config" / "default.yaml"), controller="design_a")
    records, plant = run_lockstep(cfg, tmp_path, stalls=stalls)
    rec, p = np.load(records), np.load(plant)
    lost = sum(stalls.values())
    ctl = np.flatnonzero(rec["k"] >= 0)
    assert len(ctl) == 1000 - lost and int(rec["skipped"][ctl].sum()) == lost
    # one plant row per SYNC, as one record row per cycle; a control row's sample is plant time k T
    assert len(p["t"]) == len(rec["k"])
    np.testing.assert_allclose(p["t"][ctl], rec["k"][ctl] * cfg.period, rtol=0, atol=1e-12)
    cmp = finish_bench_folder(cfg, tmp_path, records, plant, cfg.hil.duration, plots_on=False)
    print(f"skipped {stalls}: RMS e1 bench {cmp['rms_e1_bench'] * 1e3:.3f} mrad, offline "
          f"{cmp['rms_e1_offline'] * 1e3:.3f} mrad ({cmp['rms_e1_relative_difference']:+.2%})")
    assert abs(cmp["rms_e1_relative_difference"]) < 0.03, cmp


def test_paper_design_on_the_bench_stops_as_diverged_with_torque_zero(root: Path, tmp_path: Path) -> None:
    """config/paper.yaml diverges offline at 0.003 s; on the bench the controller sees its own estimate and law
    output leave the sane bounds, sends no such command and stops safely: torque 0, then 0x06 and 0x00."""
    cfg = sync_bench(load_config(root / "config" / "paper.yaml"))
    name = cfg.hil_controller()
    records, plant = run_lockstep(cfg, tmp_path, name, stop=r"the controller diverged at t = 0\.00\d s")
    rec = np.load(records)
    ctl = rec["k"] >= 0
    assert 0 < ctl.sum() < 20  # it stopped within the first samples, as the simulation diverges
    sent = rec["u"][ctl]
    assert np.isfinite(sent).all() and (np.abs(sent) <= cfg.drive.max_torque_permille / 1000.0).all()
    # the stop sequence after the control rows: torque 0 with controlword 0x06, then 0x00
    assert list(rec["controlword"][~ctl][-3:]) == [0x06, 0x00, 0x00]
    assert list(rec["u"][~ctl][-3:]) == [0.0, 0.0, 0.0]
    # the run folder says so, beside the offline simulation of the same config
    cmp = finish_bench_folder(cfg, tmp_path, records, plant, cfg.hil.duration, plots_on=False)
    assert cmp["bench_diverged_at"] == pytest.approx(0.003) and cmp["offline_diverged_at"] == pytest.approx(0.003)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["controllers"][name]["diverged"] is True and metrics["offline"][name]["diverged"] is True


def test_two_encoder_bench_equals_offline_simulation(root: Path, tmp_path: Path) -> None:
    """Design E over ``compact_dual``: the emulated drive serves the motor encoder 0x6064 in TPDO2, the records hold
    both angles (q1 the motor's, y the link's: the drive's own counts), and the bench equals the simulation bit
    for bit, the motor angle used by the observer included."""
    base = sync_bench(load_config(root / "config" / "two_encoder.yaml"), controller="design_e")
    cfg = dataclasses.replace(base, metrics=dataclasses.replace(base.metrics, window=(0.5, 1.0)))
    assert cfg.drive.pdo_layout == "compact_dual" and cfg.hil.controller == "design_e"
    n = 1000
    _, _, rec, ctl, sim = lockstep_equals_sim(cfg, tmp_path, n, controller="design_e")
    scaling = drive_scaling(cfg)
    np.testing.assert_array_equal(rec["q1"][ctl][:n], [scaling.quantise_motor(v) for v in sim["q2"]])
    assert np.all(np.isnan(rec["dq1"][ctl]))  # the layout carries no motor velocity: NaN, not 0
