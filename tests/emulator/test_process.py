"""The emulator process (`python -m emulator`) on a python-can-remote loopback bus."""

from __future__ import annotations

import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import canopen
import numpy as np
import pytest

from emulator import EDS_PATH
from emulator.__main__ import GAP_LINE, LATE_LINE, READY_LINE
from flexrt.protocol import cia301
from tests.support.config import real_drive

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

ROOT = Path(__file__).resolve().parents[2]
CONFIG = """\
rate_hz: 1000
emulator:
  clock: sync
drive:
  node_id: 3
  rated_torque_mNm: 500
controllers:
  c:
    kind: cfb_paper
    observer:
      design: {}
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"no server on port {port}")


def _emulator(cfg: Path, server: str, *args: str) -> subprocess.Popen[str]:
    """``python -m emulator CFG`` on the remote bus ``server`` (run in the config's folder), output piped."""
    return subprocess.Popen([sys.executable, "-m", "emulator", str(cfg), "--interface", "remote", "--channel", server,
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                            cwd=cfg.parent)


def _read_line(proc: subprocess.Popen[str], timeout: float) -> str:
    sel = selectors.DefaultSelector()
    assert proc.stdout is not None
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout):
        raise TimeoutError("no line from the emulator")
    return proc.stdout.readline().rstrip("\n")


@pytest.fixture
def remote_server() -> Iterator[str]:
    port = _free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", f"emu-{port}", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env())
    try:
        _wait_port(port, 10.0)
        yield f"ws://127.0.0.1:{port}/"
    finally:
        server.terminate()
        server.wait(10)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_process_serves_sdo_and_writes_record_on_signal(tmp_path: Path, remote_server: str, sig: int) -> None:
    cfg = tmp_path / "run.yaml"
    cfg.write_text(CONFIG)
    record = tmp_path / "emu.npz"
    proc = _emulator(cfg, remote_server, "--record", str(record))
    try:
        assert _read_line(proc, 20.0) == READY_LINE
        bus = can.Bus(interface="remote", channel=remote_server)
        network = canopen.Network(bus)
        network.NOTIFIER_CYCLE = 0.05
        network.connect()
        try:
            node = network.add_node(3, str(EDS_PATH))
            node.sdo.RESPONSE_TIMEOUT = 2.0
            assert node.sdo[0x1000].raw == 0x00020192
            assert node.sdo[0x6076].raw == 500
            node.nmt.state = "OPERATIONAL"
            for _ in range(5):
                network.send_message(cia301.SYNC_ID, b"")
                time.sleep(0.01)
        finally:
            network.disconnect()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    # nothing on stdout after the ready line (read above) but the notes a busy host makes: its stalls, and runs of
    # SYNCs that reached the drive too late to answer (CI: 4-5 of this test's 5, the hub behind on a loaded host)
    notes = [re.compile(re.sub(r"\\\{[^}]*\\\}", "[0-9.]+", re.escape(line)) + "$") for line in (GAP_LINE, LATE_LINE)]
    assert [line for line in out.splitlines() if not any(n.match(line) for n in notes)] == [], out
    with np.load(record) as z:
        assert z["x"].shape[1] == 4
        assert int(z["meta_syncs"]) == 5 and int(z["meta_node_id"]) == 3


def test_process_config_error_exits_2(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("drive:\n  nodeid: 3\n")
    proc = subprocess.run([sys.executable, "-m", "emulator", str(cfg), "--interface", "virtual"],
                          capture_output=True, text=True, env=_env(), timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "drive.nodeid" in proc.stderr
    assert proc.stdout == ""


def test_process_plays_the_eds_option(tmp_path: Path, remote_server: str) -> None:
    """``--eds FILE`` wins over ``drive.eds``: the drive is the file's (maxon EPOS4: TPDO1 COB-ID $NODEID+0x40000180,
    no 0x6072), with the configuration's identity in it."""
    cfg = tmp_path / "run.yaml"
    cfg.write_text(CONFIG.replace("  node_id: 3\n", "  node_id: 3\n  vendor_id: 0xFB\n"))
    eds = real_drive("maxon-epos4.eds")
    proc = _emulator(cfg, remote_server, "--eds", str(eds))
    try:
        assert _read_line(proc, 20.0) == READY_LINE
        network = canopen.Network(can.Bus(interface="remote", channel=remote_server))
        network.NOTIFIER_CYCLE = 0.05
        network.connect()
        try:
            node = network.add_node(3, str(eds))
            node.sdo.RESPONSE_TIMEOUT = 2.0
            assert node.sdo[0x1018][1].raw == 0xFB
            assert node.sdo[0x1800][1].raw == 0x40000183
            with pytest.raises(canopen.SdoAbortedError) as e:
                node.sdo.upload(0x6072, 0)
            assert e.value.code == cia301.ABORT_NO_OBJECT
        finally:
            network.disconnect()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err


@pytest.mark.parametrize(("eds", "vendor", "message"), [
    ("nowhere.eds", False, "--eds: no such file: nowhere.eds"),
    ("technosoft-ipos.eds", True, "drive.link_position: 0x60E4:1 is not an object of technosoft-ipos.eds"),
])
def test_process_eds_errors_exit_2(tmp_path: Path, eds: str, vendor: bool, message: str) -> None:
    if vendor:  # looked up when the test runs: without shared/ beside the clone only this case is skipped
        eds = str(real_drive(eds))
    cfg = tmp_path / "run.yaml"
    cfg.write_text(CONFIG)
    proc = subprocess.run([sys.executable, "-m", "emulator", str(cfg), "--interface", "virtual", "--eds", eds],
                          capture_output=True, text=True, env=_env(), timeout=60, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and message in proc.stderr
    assert proc.stdout == ""


def test_main_in_process_refuses_auto_interface(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emulator.__main__ import main

    cfg = tmp_path / "run.yaml"
    cfg.write_text(CONFIG)
    assert main([str(cfg)]) == 2  # bus.interface defaults to auto
    assert "auto" in capsys.readouterr().err
