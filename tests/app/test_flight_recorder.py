"""The flight recorder on the real bench: `flexrt hil` with the controller, or the emulator, SIGKILLed mid-run.

Each test runs ``flexrt hil config/default.yaml --duration 2`` as a user would, waits until the victim's stream
on disk shows 0.5 s (emulator) or 1 s (controller) of control, SIGKILLs the victim at a random moment of the next
50 ms and notes the time (CLOCK_MONOTONIC, the machine's, the clock the emulator's ``wall`` column is on). Then: the
dead process's ``.npz`` was rebuilt from the run's recording ``run.mcap`` (said in one line), the records reach to
within :data:`LOSS` of the kill (the MCAP, read by the ``mcap`` package, to within :data:`MCAP_LOSS`), the run
folder was finished, and after the controller's death the drive's own record shows its watchdog: EMCY 0x8250, quick
stop, the 0x6087 ramp to zero. A bench that a watchdog stopped before the kill (a stall of a
busy host) is run again, :data:`ATTEMPTS` times at most.
"""

from __future__ import annotations

import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from flexrt.config import load_config
from flexrt.master.records import FLAG_MISSED
from flexrt.protocol import cia301, cia402
from flexrt.recording import plant
from tests.support.hilproc import CONFIG, ROOT, HilProcess

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

LOSS = 0.2  # [s] the issue allows ~100 ms lost; flushes are every 50 ms, the rest is margin for a busy host
MCAP_LOSS = 0.1  # [s] the promise for run.mcap: the recorder takes every row the stream had
KILL_AFTER = 0.5  # [s] of control on disk before the kill
KILL_CONTROLLER_AFTER = 1.0  # [s]: there design A holds ~0.1 N m (offline: 0.09-0.12 N m over 0.75-1.25 s)


ATTEMPTS = 3  # benches, when one is stopped by a watchdog (a host stall) before the kill


OWN_RECORDS = re.compile(r"^\s*-> \S*records\.npz", re.M)  # flexrt run wrote its records itself: it had stopped


def killed_mid_run(out: Path, victim: str, stream: str,
                   done: Callable[[np.ndarray], bool]) -> tuple[HilProcess, float, int]:
    """A finished bench whose ``victim`` was SIGKILLed once ``stream`` was ``done``, the kill time [s, monotonic]
    and the bench's exit code. A bench that a watchdog stopped before (a stall of this busy host) is not what is
    tested here: it is run again; so is one whose controller, the victim, had already stopped by itself when the
    kill came (CI: a 16 ms emulator stall stopped it at t = 1.00 s, the moment the test killed it, and it had
    written its own records)."""
    for _ in range(ATTEMPTS):
        bench = HilProcess(out, 2.0)
        if bench.wait_rows(stream, done, timeout=90.0):
            pid = bench.pid(victim)
            assert pid is not None, bench.text
            time.sleep(random.uniform(0.0, 0.06))  # a random moment of the next flush interval (one was just seen)
            os.kill(pid, signal.SIGKILL)
            killed = time.monotonic()
            code = bench.finish()
            if not (victim == "controller" and OWN_RECORDS.search(bench.text + bench.err)):
                return bench, killed, code
        else:
            bench.finish()
        shutil.rmtree(out, ignore_errors=True)
    raise AssertionError(f"{ATTEMPTS} benches stopped by themselves before the kill:\n{bench.text}{bench.err}")


def npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_sigkill_of_the_controller_leaves_its_records_and_the_drives_watchdog_ramp(tmp_path: Path) -> None:
    cfg = load_config(CONFIG)
    out = tmp_path / "run"
    bench, killed, code = killed_mid_run(out, "controller", "records.stream",
                                         lambda r: r["k"].max() * cfg.period >= KILL_CONTROLLER_AFTER)
    text = bench.text + bench.err
    assert code != 0 and "Traceback" not in text, text
    assert re.search(r"records\.npz missing .*: recovered from run\.mcap, \d+ rows to t = ", text), text
    assert "controller was killed (SIGKILL)" in text
    for name in ("records.npz", "timing.json", "plant.npz", "metrics.json", "timing.png"):
        assert (out / name).exists(), name
    rec, p = npz(out / "records.npz"), npz(out / "plant.npz")
    assert str(rec["meta"]).find('"recovered": "run.mcap"') >= 0
    # the last recorded cycle: its SYNC as the drive received it (same k as the released plant row's t)
    k_last = int(rec["k"].max())
    j = int(np.nanargmin(np.abs(p["t"] - k_last * cfg.period)))  # wall clock: plant time within a period of k T
    assert abs(p["t"][j] - k_last * cfg.period) < 0.5 * cfg.period
    sync_wall = p["wall"][j]
    assert 0.0 <= killed - sync_wall <= LOSS, (killed - sync_wall, text)
    # run.mcap as a ROS tool reads it (the mcap package's reader, ROS 2's CDR decoder): the records reach the kill
    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        last = [m for _s, _c, _m, m in reader.iter_decoded_messages(topics=["/records"])][-1]
    stamped = rec["sync_before"][np.isfinite(rec["sync_before"])]
    assert last.sync_before == stamped[-1] and 0.0 <= killed - last.sync_before <= MCAP_LOSS, \
        (killed - last.sync_before, text)
    # the drive went on alone: its SYNC watchdog, then the quick stop ramp to zero, all of it in plant.npz
    last_sync = p["wall"][-1]
    assert 0.0 <= killed - last_sync <= 0.05 + 0.05  # the controller's last SYNC: just before the kill
    after = p["drive_wall"] > last_sync
    wall, tau = p["drive_wall"][after], p["drive_tau"][after]
    emcy = np.flatnonzero(np.diff(p["drive_emcys"]) > 0) + 1
    emcy = emcy[p["drive_wall"][emcy] > last_sync]
    assert len(emcy) >= 1 and p["drive_error_code"][emcy[0]] == cia301.EMCY_RPDO_TIMEOUT, text
    fired = p["drive_wall"][emcy[0]] - last_sync
    watchdog = cfg.emulator.sync_timeout_periods * cfg.period
    assert watchdog <= fired <= watchdog + 0.1
    slope = cfg.drive.torque_slope_permille_s / 1000.0 * cfg.drive.rated_torque_mNm / 1000.0  # [N m/s]
    tau0 = abs(p["tau"][-1])  # the torque the drive held at the last SYNC
    assert tau0 >= 0.06, tau0  # more than one catch-up step of the ramp (5 ms poll + 1 ms at 10 N m/s)
    states = plant.state_names(p["drive_state"][after])
    assert cia402.DriveState.QUICK_STOP_ACTIVE.value in states
    assert states[-1] == cia402.DriveState.SWITCH_ON_DISABLED.value  # 0x605A = 2: quick stop, then disabled
    assert tau[-1] == 0.0 and (np.diff(np.abs(tau)) <= 0.0).all()
    ramp = wall[np.flatnonzero(tau == 0.0)[0]] - p["drive_wall"][emcy[0]]
    assert ramp >= tau0 / slope - 0.012  # a ramp, not a cut (minus the catch-up steps of its timers)
    assert (-np.diff(np.abs(tau)) <= slope * (np.diff(wall) + 0.012) + 1e-9).all()
    # `flexrt recover RUN_DIR` does the same for a folder nobody finished (here: as if flexrt hil had died too)
    for name in ("records.npz", "timing.json", "metrics.json"):
        (out / name).unlink()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "flexrt", "recover", str(out)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and r.stderr == "", (r.stdout, r.stderr)
    assert re.search(r"^flexrt recover: records\.npz missing .*: recovered from run\.mcap, \d+ rows", r.stdout,
                     re.M), r.stdout
    assert "RMS e1 bench" in r.stdout and (out / "metrics.json").exists()
    assert npz(out / "records.npz")["k"].tobytes() == rec["k"].tobytes()


def test_sigkill_of_the_emulator_leaves_its_plant_rows(tmp_path: Path) -> None:
    cfg = load_config(CONFIG)
    out = tmp_path / "run"
    def half_a_second(rows: np.ndarray) -> bool:
        return np.nanmax(rows["t"][rows["kind"] == plant.KIND_SYNC], initial=-1.0) >= KILL_AFTER

    bench, killed, code = killed_mid_run(out, "emulator", "plant.stream", half_a_second)
    text = bench.text + bench.err
    assert code != 0 and "Traceback" not in text, text
    assert re.search(r"plant\.npz missing .*: recovered from run\.mcap, \d+ rows to t = ", text), text
    for name in ("records.npz", "timing.json", "plant.npz", "metrics.json"):
        assert (out / name).exists(), name
    p = npz(out / "plant.npz")
    assert str(p["meta_recovered"]) == "run.mcap"
    assert 0.0 <= killed - p["drive_wall"][-1] <= LOSS, (killed - p["drive_wall"][-1], text)
    assert np.nanmax(p["t"]) >= KILL_AFTER
    # the controller saw the drive go silent (max_missed samples in a row) and stopped by itself, at zero torque
    rec = npz(out / "records.npz")
    control = np.flatnonzero(rec["k"] >= 0)
    tail = rec["flags"][control[-cfg.supervision.max_missed:]]
    assert ((tail & FLAG_MISSED) != 0).all()
    assert list(rec["u"][-3:]) == [0.0, 0.0, 0.0]
    assert yaml.safe_load((out / "config.yaml").read_text())["hil"]["duration"] == 2.0
