"""The bus log survives a SIGKILL of the bus server: everything older than ~100 ms is on disk, readable."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import can
import pytest

from flexrt.bus.loopback import LoopbackServer
from tests.bus.clients import remote

RATE = 200.0  # [frames/s]: 1.5 s is ~9 KB of candump lines, less than a default file buffer would hold back
LOST_AT_MOST = 0.2  # [s] frames sent longer ago than this before the kill must be in the log


def _read(path: Path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return list(reader)


def _send_then_kill(tmp_path: Path, seconds: float, idle: float, stock: bool = False
                    ) -> tuple[list[float], list[can.Message]]:
    """Send a counted frame every 1/RATE s for ``seconds``, wait ``idle``, SIGKILL the server; (ages at the kill
    [s], the log as python-can reads it)."""
    log = tmp_path / "bus.log"
    srv = LoopbackServer(bus_log=log, stock=stock).start()
    sent: list[float] = []
    tx = None
    try:
        tx = remote(srv.url)
        start = time.monotonic()
        for i in range(int(seconds * RATE)):
            time.sleep(max(0.0, start + i / RATE - time.monotonic()))
            tx.send(can.Message(arbitration_id=0x181, data=i.to_bytes(4, "big"), is_extended_id=False))
            sent.append(time.monotonic())
        time.sleep(idle)
        assert srv.proc is not None
        os.killpg(srv.proc.pid, signal.SIGKILL)
        killed = time.monotonic()
        srv.proc.wait(5)
    finally:
        srv.stop()
        if tx is not None:
            try:
                tx.shutdown()
            except OSError:  # its hub is gone, the close handshake with it
                tx.socket.close()
                can.BusABC.shutdown(tx)
    return [killed - t for t in sent], _read(log)


@pytest.mark.parametrize("stock", [False, True], ids=["hub", "stock"])
def test_frames_flowing_up_to_the_kill_are_on_disk(tmp_path: Path, stock: bool) -> None:
    ages, frames = _send_then_kill(tmp_path, 1.5, 0.0, stock)
    logged = {int.from_bytes(m.data, "big") for m in frames if m.arbitration_id == 0x181}
    must = {i for i, age in enumerate(ages) if age > LOST_AT_MOST}
    assert len(must) > 200 and must <= logged, sorted(must - logged)[:10]
    assert len(frames) == len(logged)  # whole lines only: every record parses, none twice


def test_an_idle_hub_has_flushed_everything(tmp_path: Path) -> None:
    ages, frames = _send_then_kill(tmp_path, 0.1, 0.3)
    assert [int.from_bytes(m.data, "big") for m in frames] == list(range(len(ages)))
