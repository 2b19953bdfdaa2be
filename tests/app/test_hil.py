"""Bus resolution, the loopback server, a cross-process run, and the HIL orchestration (real time: marked)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import flexrt.app.bench.hil as hil
from emulator.__main__ import READY_LINE
from flexrt.app.run import execute
from flexrt.bus.loopback import LoopbackServer
from flexrt.bus.resolve import open_bus, resolve_bus, vcan0_up
from flexrt.config import BusConfig, load_config, to_mapping
from flexrt.errors import BusError
from flexrt.master.records import ROW
from flexrt.recording import mcaprun
from tests.support.config import make_config
from tests.support.hilproc import in_control_after_stalls, pid_alive
from tests.support.pd import PdStep

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

ROOT = Path(__file__).resolve().parents[2]


def test_open_bus_errors_are_one_line() -> None:
    with pytest.raises(BusError, match=r"^cannot open CAN bus nosuchinterface:x: ") as e:
        open_bus(BusConfig("nosuchinterface", "x"))
    assert "\n" not in str(e.value)
    with pytest.raises(BusError, match=r"cannot open CAN bus remote:ws://127.0.0.1:1/"):
        open_bus(BusConfig("remote", "ws://127.0.0.1:1/"))


def test_auto_resolves_to_a_loopback_server_and_stops_it() -> None:
    if vcan0_up():
        pytest.skip("vcan0 is up here: auto resolves to it")
    with resolve_bus(BusConfig("auto")) as rb:
        assert rb.kind == "loopback" and rb.config.interface == "remote"
        assert rb.config.channel.startswith("ws://127.0.0.1:")
        assert "python-can-remote" in rb.description
        pid = rb.server.pid
        a, b = open_bus(rb.config), open_bus(rb.config)
        import can

        a.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        m = b.recv(2.0)
        assert m is not None and m.arbitration_id == 0x123
        a.shutdown()
        b.shutdown()
    assert not pid_alive(pid)  # gone, or a zombie: ended


def test_run_across_processes_through_the_loopback_bus(tmp_path: Path) -> None:
    """The controller here, the emulator process (`python -m emulator CONFIG --interface remote --channel URL`) on
    the python-can-remote server: bring-up, enable, control, stop; the emulator writes its record on SIGTERM."""
    rate = 200.0
    # a busy host stalls the processes for tens of ms (CI machines are busy): 40 periods (200 ms) of misses and no
    # following-error stop, which are the bench's judgement of stalls, not this test's subject
    cfg = make_config(rate, hil={"duration": 1.0}, supervision={"max_missed": 40, "max_following_error": None},
                      emulator={"sync_timeout_periods": 40})
    cfg_path = tmp_path / "config.yaml"
    cfg_path.write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    plant = tmp_path / "plant.npz"
    with LoopbackServer() as srv:
        drive = subprocess.Popen([sys.executable, "-m", "emulator", str(cfg_path), "--interface", "remote",
                                  "--channel", srv.url, "--record", str(plant)],
                                 stdout=subprocess.PIPE, text=True, start_new_session=True,
                                 env=dict(os.environ, PYTHONPATH=str(ROOT)))
        try:
            assert drive.stdout is not None
            assert drive.stdout.readline().strip() == READY_LINE
            outcome = execute(cfg, tmp_path, duration=1.0, bus_cfg=BusConfig("remote", srv.url),
                              step_factory=lambda c, n: PdStep(c), mcap=True)
        finally:
            drive.terminate()
            rc = drive.wait(20)
    assert rc == 0  # SIGTERM: torque to zero, record written, exit 0
    assert outcome.error is None, outcome.error
    assert outcome.result.completed
    timing = json.loads((tmp_path / "timing.json").read_text())
    for key in ("rate_hz", "cycles", "missed", "overruns", "bad_frames", "scheduler", "bus"):
        assert key in timing
    for key in ("wake_lateness_us", "sample_to_command_us", "compute_us"):
        assert set(timing[key]) >= {"p50", "p99", "p999", "max"}
    assert timing["missed"] <= 40, timing
    with np.load(tmp_path / "records.npz") as r:
        ctl = r["k"] >= 0
        assert ctl.sum() == timing["cycles"] and r["k"][ctl][0] == 0 and r["k"][ctl][-1] == 199
        # functional check (timing: the benchmark): every control period is a record row or a period skipped after
        # an overrun, counted as such; a busy host makes overruns (in enabling and stopping too), a lost period
        # would not add up
        k, skipped = r["k"][ctl].astype(np.int64), r["skipped"][ctl].astype(np.int64)
        assert np.array_equal(np.diff(k), 1 + skipped[1:]), (k, skipped)
        assert list(r["controlword"][-3:][:2]) == [0x06, 0x00]
        assert abs(np.nanmean(r["y"][ctl][-20:]) - 0.5) < 0.15
        # the run's recording, beside the loop (flexrt run's recorder process): every record, bit for bit
        run = mcaprun.read_run(tmp_path / mcaprun.FILE)
        assert run.finished and set(run.rows) >= {"/records", "/tracking"}
        for name in ROW.names:
            assert np.array_equal(run.rows["/records"][name], r[name], equal_nan=True), name
        assert "config.yaml" in run.attachments and run.metadata["flexrt"]["python_can"]
    with np.load(plant) as p:  # the drive process's side: it followed the loop through enable, control, stop
        assert int(p["meta_syncs"]) >= 200 and int(p["meta_internal_errors"]) == 0
        assert np.isfinite(p["t"]).sum() >= 150 and p["tau"][-1] == 0.0


def test_hil_never_leaves_a_child_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An emulator that never gets ready: HilError, and its process group is gone."""
    monkeypatch.setattr(hil, "READY_TIMEOUT", 1.0)
    cfg = load_config(ROOT / "config" / "default.yaml")
    pids: list[int] = []
    orig = hil.Child.start

    def start(self, env=None):
        out = orig(self, env)
        pids.append(self.proc.pid)
        return out

    monkeypatch.setattr(hil.Child, "start", start)
    with pytest.raises(hil.HilError, match=r"emulator not ready after 1 s"):
        hil.run_hil(cfg, ROOT / "config" / "default.yaml", tmp_path, duration=1.0, echo_children=False,
                    emulator_cmd=[sys.executable, "-c", "import time; time.sleep(60)"], log=lambda s: None)
    assert pids and not any(pid_alive(p) for p in pids)


def test_hil_real_time_run(tmp_path: Path) -> None:
    """3 s of `flexrt hil config/default.yaml` (1 kHz, wall clock) with the real emulator over the loopback bus;
    timing percentiles with generous margin (never the max) and tracking against the offline simulation."""
    cfg_path = ROOT / "config" / "default.yaml"
    base = load_config(cfg_path)
    # The drive's watchdogs have their own tests (lockstep, exact). Here a stall of this VM longer than the
    # default 20 periods without SYNC (seen once in CI) would end the run by the watchdog's design: give them
    # 200 ms so that the test measures timing and tracking, which is what it is for.
    cfg = dataclasses.replace(base, drive=dataclasses.replace(base.drive, heartbeat_timeout_ms=1000),
                              emulator=dataclasses.replace(base.emulator, sync_timeout_periods=200))
    out = tmp_path / "run"
    res = hil.run_hil(cfg, cfg_path, out, duration=3.0, log=lambda s: None, echo_children=False)
    t = res.timing or {}
    assert res.exit_codes == {"emulator": 0, "controller": 0}, (
        res.controller_error, {key: t.get(key) for key in ("cycles", "missed", "overruns", "skipped_periods")})
    assert t["completed"] and t["cycles"] + t["skipped_periods"] == 3000
    assert t["missed_fraction"] <= 0.10  # generous: the benchmark measures ~1-3 % on this VM's loopback bus
    # the targets (wake p99 50 us, sample-to-command p99 400 us) are benchmarks/bench_hil.py's figures; here the
    # median with a wide margin, and a p99 that only a broken loop misses: a busy CI host gave a p99 of 519 us
    assert t["wake_lateness_us"]["p50"] <= 100
    assert t["wake_lateness_us"]["p99"] <= 2000
    assert t["sample_to_command_us"]["p50"] <= 400
    assert t["sample_to_command_us"]["p99"] <= 2000
    cmp = res.summary
    assert cmp is not None and cmp["rms_e1_bench"] is not None
    # the benchmark measures the bench within a few % of the offline simulation; late or missed frames on a loaded
    # VM cost more, so the test only bounds it generously
    assert abs(cmp["rms_e1_relative_difference"]) <= 1.0, cmp
    assert cmp["rms_e1_bench"] < 0.02
    for name in ("records.npz", "timing.json", "plant.npz", "bus.log", "timing.png", "metrics.json", "trace.npz",
                 "fig3_tracking.png", "config.yaml"):
        assert (out / name).exists(), name
    assert (out / "bus.log").stat().st_size > 1000


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_ctrl_c_on_flexrt_hil_stops_safely_and_keeps_the_run_folder(tmp_path: Path, signame: str) -> None:
    """SIGINT to `flexrt hil` mid-run (what Ctrl-C in a terminal sends), or SIGTERM (`kill`): exit 130 with one
    line, no traceback, no process left; the controller's stop sequence ran (torque 0, then 0x06 and 0x00) and the
    run folder holds the records and the comparison with the offline simulation of what was run."""
    import re
    import signal

    bench = in_control_after_stalls(tmp_path / "run")
    out = bench.out
    bench.proc.send_signal(getattr(signal, signame))
    bench.finish(60)
    proc, text, err = bench.proc, bench.text, bench.err
    assert proc.returncode == 130, (text, err)
    assert "Traceback" not in err and "Traceback" not in text
    assert err.strip().splitlines()[-1].startswith("flexrt hil: interrupted; stopped by SIGINT")
    pids = [int(p) for p in re.findall(r"pid (\d+)", text)]
    assert len(pids) >= 2 and not any(pid_alive(p) for p in pids)  # bus server, emulator, controller
    rec = np.load(out / "records.npz")
    ctl = rec["k"] >= 0
    assert 500 < ctl.sum() < 19000
    assert list(rec["controlword"][-3:]) == [0x06, 0x00, 0x00] and list(rec["u"][-3:]) == [0.0, 0.0, 0.0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["comparison"]["rms_e1_bench"] is not None
    assert "bench vs offline" in text or "RMS e1 bench" in text


@pytest.mark.parametrize("time_scale", [1.0, 40.0])
def test_bench_cpu_polling_only_at_real_speed_and_restored_on_failure(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch,
                                                                       time_scale: float) -> None:
    """realtime.poll_cpus: at real speed CPU 0 idles by polling for the run (when this machine lets us) and gets its
    setting back even when the bench fails; in slow motion it is left alone."""
    from flexrt.rt.process import CPU_RESUME_LATENCY

    monkeypatch.setattr(hil, "READY_TIMEOUT", 1.0)
    cfg = load_config(ROOT / "config" / "default.yaml")
    assert cfg.realtime.poll_cpus == (0,)
    f = Path(CPU_RESUME_LATENCY.format(0))
    before = f.read_text() if f.exists() else None
    writable = before is not None and os.access(f, os.W_OK)
    said: list[str] = []
    seen: list[str] = []

    def log(s: str) -> None:
        said.append(s)
        if "idle by polling" in s:
            seen.append(f.read_text().strip())  # the setting while the bench runs

    with pytest.raises(hil.HilError, match=r"emulator not ready after 1 s"):
        hil.run_hil(cfg, ROOT / "config" / "default.yaml", tmp_path, duration=1.0, echo_children=False,
                    clock="sync", time_scale=time_scale,
                    emulator_cmd=[sys.executable, "-c", "import time; time.sleep(60)"], log=log)
    polled = any("idle by polling" in s for s in said)
    assert polled == (writable and time_scale == 1.0), said
    if polled:
        assert "n/a" in seen
    if before is not None:
        assert f.read_text() == before  # restored on the failing exit path
