"""Smoke tests on real SocketCAN vcan0: python-can, kernel timestamps, can-utils peers.

Run them where vcan0 exists, normally inside the micro-VM:

    scripts/vcan-vm -- .venv/bin/python -m pytest -m vcan tests/vcan -p no:cacheprovider

Outside (no vcan0) they skip; inside the VM (VCAN_VM_GUEST=1) a missing vcan0 is a failure.
"""

from __future__ import annotations

import os
import re
import select
import statistics
import subprocess
import time
from collections.abc import Iterator

import pytest

can = pytest.importorskip("can")

from tests.vcan.vcanlib import CHANNEL, tool  # noqa: E402

pytestmark = [pytest.mark.vcan, pytest.mark.usefixtures("need_vcan")]

# Clock agreement between kernel receive timestamps and time.time(); generous for TCG emulation.
TS_SLACK_S = 5.0


@pytest.fixture
def bus_pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    tx = can.Bus(interface="socketcan", channel=CHANNEL)
    rx = can.Bus(interface="socketcan", channel=CHANNEL)
    try:
        yield tx, rx
    finally:
        tx.shutdown()
        rx.shutdown()


def _frames() -> list[can.Message]:
    out = [
        can.Message(arbitration_id=0x000, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x181, data=bytes([0x11, 0x22, 0x33, 0x44, 0x55]), is_extended_id=False),
        can.Message(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=b"\xde\xad\xbe\xef", is_extended_id=True),
    ]
    for i in range(20):
        out.append(can.Message(arbitration_id=0x200 + i, data=bytes([i] * (i % 9)), is_extended_id=False))
    return out


def _recv_matching(bus: can.BusABC, want: int, timeout: float) -> list[can.Message]:
    got: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(got) < want:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        msg = bus.recv(left)
        if msg is not None:
            got.append(msg)
    return got


def test_python_can_round_trip_with_kernel_timestamps(bus_pair: tuple[can.BusABC, can.BusABC]) -> None:
    tx, rx = bus_pair
    sent = _frames()
    stamps_before: list[float] = []
    for msg in sent:
        stamps_before.append(time.time())
        tx.send(msg, timeout=1.0)
    got = _recv_matching(rx, len(sent), timeout=10.0)
    t_after = time.time()

    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent
    ]
    assert all(m.channel == CHANNEL for m in got)
    ts = [m.timestamp for m in got]
    # Kernel timestamps (SO_TIMESTAMP) are wall-clock, in order, and no earlier than the send call.
    assert ts == sorted(ts)
    for before, stamp in zip(stamps_before, ts, strict=True):
        assert before - 0.01 <= stamp <= t_after + 0.01, (before, stamp, t_after)
    assert t_after - ts[-1] < TS_SLACK_S


def test_candump_log_captures_python_can_frames(bus_pair: tuple[can.BusABC, can.BusABC]) -> None:
    tx, _ = bus_pair
    line_re = re.compile(r"^\((\d+\.\d{6})\) (\S+) ([0-9A-F]{3}|[0-9A-F]{8})#([0-9A-F]*)$")
    sync = can.Message(arbitration_id=0x5A5, data=b"SYNC", is_extended_id=False)
    end = can.Message(arbitration_id=0x5A6, data=b"END", is_extended_id=False)
    candump = [tool("candump"), "-L", CHANNEL]
    proc = subprocess.Popen(candump, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    lines: list[str] = []
    pending = b""

    def read_lines(wait: float) -> bool:
        """Read what candump printed within ``wait`` seconds into ``lines``; False at EOF."""
        nonlocal pending
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            return True
        chunk = os.read(fd, 65536)
        if not chunk:
            return False
        pending += chunk
        *complete, pending = pending.split(b"\n")
        lines.extend(c.decode() for c in complete)
        return True

    def wait_for(frame: str, timeout: float, resend: can.Message | None = None) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if resend is not None:
                tx.send(resend, timeout=1.0)
            if not read_lines(0.2):
                return False
            if any(line.endswith(" " + frame) for line in lines):
                return True
        return False

    try:
        # candump has no "ready" signal: repeat a sync frame until it shows up, then drop what came before.
        assert wait_for("5A5#53594E43", 20.0, resend=sync), f"candump never saw the sync frame: {lines}"
        read_lines(0.3)
        del lines[:]
        sent = _frames()
        t0 = time.time()
        for msg in sent:
            tx.send(msg, timeout=1.0)
        tx.send(end, timeout=1.0)
        assert wait_for("5A6#454E44", 20.0), f"candump never saw the end frame: {lines}"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    t1 = time.time()

    parsed = []
    for line in lines:
        m = line_re.match(line)
        assert m, f"unparsable candump -L line: {line!r}"
        stamp, iface, ident, data = m.groups()
        assert iface == CHANNEL
        assert t0 - 0.01 <= float(stamp) <= t1 + 0.01
        parsed.append((int(ident, 16), len(ident) == 8, bytes.fromhex(data)))
    frames = [p for p in parsed if p[0] != 0x5A5][:-1]  # drop late sync repeats and the end frame
    assert frames == [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent]


def test_cangen_frames_reach_python_can() -> None:
    count, ident = 200, 0x1A5
    rx = can.Bus(
        interface="socketcan",
        channel=CHANNEL,
        can_filters=[{"can_id": ident, "can_mask": 0x7FF, "extended": False}],
    )
    try:
        # fixed ID, DLC 8, payload = little-endian frame counter from 0, 1 ms gap.
        done = subprocess.run(
            [tool("cangen"), CHANNEL, "-n", str(count), "-g", "1", "-I", f"{ident:X}", "-L", "8", "-D", "i"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        got = _recv_matching(rx, count, timeout=10.0)
        extra = rx.recv(0.2)
    finally:
        rx.shutdown()

    assert len(got) == count
    assert extra is None, f"more frames than cangen sent: {extra}"
    assert {m.arbitration_id for m in got} == {ident}
    assert [int.from_bytes(m.data, "little") for m in got] == list(range(count))
    # The kernel stamps each frame when it is sent, so the 1 ms cangen gap shows in the timestamps even if
    # python reads them in bursts (userspace stamps would bunch up).
    gaps = [b.timestamp - a.timestamp for a, b in zip(got, got[1:], strict=False)]
    assert min(gaps) >= 0.0
    assert statistics.median(gaps) >= 0.0009, statistics.median(gaps)
    assert abs(time.time() - got[-1].timestamp) < 60
