"""Time-stamped samples on a real bench run (``flexrt hil``, the emulator process on the loopback bus): the offsets
the step was told against the drive's own record of when it latched (real time: marked)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import flexrt.app.bench.hil as hil
from benchmarks.stampcheck import latch_per_row, stamp_errors
from flexrt.config import RunConfig, load_config
from flexrt.master.records import FLAG_MISSED

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

ROOT = Path(__file__).resolve().parents[2]


STARVED = 0.2  # a run that stopped with this share of its control cycles missed or more: the host starved it
ATTEMPTS = 3


def _completed_run(cfg: RunConfig, cfg_path: Path, tmp_path: Path) -> Path:
    """The folder of a 2 s bench that completed. A run that stopped after a fifth or more of its samples came too
    late is run again (a loaded host: CI, 417 of 1512 missed then a diverged stop at 1.5 s; 52 in a row in the
    start-up transient another time), and when all of :data:`ATTEMPTS` were starved the test is skipped with the
    counts; any other stop fails it. What design A rides through is for the lockstep tests to say, with the host
    out of it (``test_design_a_rides_through_bursts_of_lost_samples``: 28 % lost in bursts)."""
    starved = []
    for attempt in range(ATTEMPTS):
        out = tmp_path / f"run{attempt}"
        res = hil.run_hil(cfg, cfg_path, out, duration=2.0, log=lambda s: None, echo_children=False)
        if res.exit_codes == {"emulator": 0, "controller": 0}:
            return out
        with np.load(out / "records.npz") as r:
            control = r["k"] >= 0
            missed = int(np.count_nonzero(control & ((r["flags"] & FLAG_MISSED) != 0)))
            cycles = int(np.count_nonzero(control))
        assert res.exit_codes["emulator"] == 0 and missed >= STARVED * cycles, (res.controller_error, missed, cycles)
        starved.append(f"{missed} of {cycles} samples missed, then: {res.controller_error}")
    pytest.skip(f"the host starved every bench: {'; '.join(starved)}")


@pytest.mark.parametrize(("source", "layout"), [("sync_echo", "compact"), ("drive", "compact_stamped")])
def test_the_stamps_give_the_drives_latch_instant(tmp_path: Path, source: str, layout: str) -> None:
    """2 s of the default bench with ``sensing.timestamps`` ``sync_echo`` (the SYNC echo's bus stamp) or ``drive``
    (the emulated drive's 0x1013 in TPDO2): the offsets the step used match the true latch's offsets from the grid
    (measured: ~1 us std; 20 us at the 95th percentile is a loaded host's margin), the send stamp is the worse
    source (it misses the bus's path), and the run completes."""
    cfg_path = ROOT / "config" / "default.yaml"
    base = load_config(cfg_path)
    cfg = dataclasses.replace(base, sensing=dataclasses.replace(base.sensing, timestamps=source),
                              drive=dataclasses.replace(base.drive, heartbeat_timeout_ms=1000, pdo_layout=layout),
                              emulator=dataclasses.replace(base.emulator, sync_timeout_periods=200),
                              hil=dataclasses.replace(base.hil, controller="design_a"),  # rides out 100 coasted samples
                              # a loaded host's stalls: not ours
                              # (and the start-up transient's following error after such a stall: what this
                              # test measures is the stamps)
                              supervision=dataclasses.replace(base.supervision, max_missed=200,
                                                              max_following_error=None))
    out = _completed_run(cfg, cfg_path, tmp_path)
    err = stamp_errors(out)
    assert err["told"]["n"] > 1000  # half the samples at least: the rest missed on a busy host, counted
    assert err["told"]["offset_std"] < 20.0, err
    assert err["sync_after"]["offset_std"] > err["told"]["offset_std"], err
    with np.load(out / "records.npz") as r:
        k, told = r["k"], r["sample_offset_us"]
    wall = latch_per_row(out, len(k))
    ctl = np.flatnonzero((k >= 0) & np.isfinite(told))
    true = (wall[ctl] - wall[ctl[0]] - (k[ctl] - k[ctl[0]]) * cfg.period) * 1e6
    used = np.isfinite(true)
    assert used.sum() > 1000
    # 95 % within 20 us: the echo's stamp is the hub's receive time, and in 2-4 % of the samples of a CI bench the hub
    # took 20-30 us to get to it (p95 4.5, p99 22.5 us there); the drive's own stamp has no such tail (p99 1.6 us)
    assert np.percentile(np.abs(told[ctl][used] - true[used]), 95) < 20.0
