"""python-can's ``send_periodic`` and canopen's SYNC producer on the hub: a real hub process, stock clients."""

from __future__ import annotations

import signal
import statistics
import threading
import time
from collections.abc import Iterator

import can
import canopen
import pytest
from can_remote.protocol import RemoteError

from flexrt.bus.loopback import LoopbackServer
from flexrt.bus.wshub import WebsocketHub
from tests.bus.clients import client_process, collect, drain, remote

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

PERIOD = 0.01  # [s]


@pytest.fixture()
def hub() -> Iterator[LoopbackServer]:
    with LoopbackServer() as srv:
        yield srv


def _msg(arb_id: int, data: bytes = b"\x01") -> can.Message:
    return can.Message(arbitration_id=arb_id, data=data, is_extended_id=False)


def _of(frames: list[can.Message], arb_id: int) -> list[can.Message]:
    return [m for m in frames if m.arbitration_id == arb_id]


def test_send_periodic_on_a_grid_until_stopped_several_per_client(hub: LoopbackServer) -> None:
    tx, rx = remote(hub.url), remote(hub.url)
    try:
        fast = tx.send_periodic(_msg(0x123), PERIOD)
        slow = tx.send_periodic(_msg(0x124, b"\x02\x03"), 2 * PERIOD)
        got = collect(rx, 1.0)
        fast.stop()
        a, b = _of(got, 0x123), _of(got, 0x124)
        assert 85 <= len(a) <= 102 and 40 <= len(b) <= 52, (len(a), len(b))
        assert all(bytes(m.data) == b"\x02\x03" for m in b)
        stamps = [m.timestamp for m in a]
        diffs = [t1 - t0 for t0, t1 in zip(stamps, stamps[1:], strict=False)]
        assert abs(statistics.median(diffs) - PERIOD) < 0.5e-3
        # no drift: the stamps stay on one grid, whatever the lateness of the frames before (a task that waits a
        # period after each late send drifts by its lateness every frame: ~0.1 ms here, 5 ms after 50 frames)
        k, offset = 0, [0.0]
        for d, t in zip(diffs, stamps[1:], strict=True):
            k += round(d / PERIOD)
            offset.append(t - stamps[0] - k * PERIOD)
        base = statistics.quantiles(offset, n=10)[0]  # the grid, as the on-time frames show it
        assert statistics.median(o - base for o in offset[len(offset) // 2:]) < 1e-3, offset[-10:]
        collect(rx, 0.1)  # frames in flight before the stop reached the hub
        after = collect(rx, 0.3)
        assert _of(after, 0x123) == [] and len(_of(after, 0x124)) >= 10  # the other task runs on
        slow.stop()
    finally:
        tx.shutdown()
        rx.shutdown()


def test_duration_is_honoured(hub: LoopbackServer) -> None:
    tx, rx = remote(hub.url), remote(hub.url)
    try:
        tx.send_periodic(_msg(0x130), PERIOD, duration=0.2)
        got = _of(collect(rx, 0.6), 0x130)
        assert 15 <= len(got) <= 20, len(got)  # fewer only if the host stalled (skipped periods)
        assert got[-1].timestamp - got[0].timestamp < 0.2 + 0.2  # receive stamps: a host stall delays a frame (CI:
        # 0.216 s); a task that ignored the duration would still be sending at 0.6 s, and the count holds it
    finally:
        tx.shutdown()
        rx.shutdown()


_KILLED_CLIENT = """
import sys, time, can
bus = can.Bus(interface="remote", channel=sys.argv[1])
bus.send_periodic(can.Message(arbitration_id=0x321, data=b"\\x07", is_extended_id=False), 0.01)
print("ready", flush=True)
time.sleep(60)
"""


def test_the_tasks_of_a_client_end_when_it_disconnects(hub: LoopbackServer) -> None:
    rx = remote(hub.url)
    proc = client_process(_KILLED_CLIENT, hub.url)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        assert len(_of(collect(rx, 0.3), 0x321)) >= 15
        proc.send_signal(signal.SIGKILL)  # no periodic_stop: only the closed socket tells the hub
        proc.wait(5)
        collect(rx, 0.2)
        assert _of(collect(rx, 0.3), 0x321) == []
    finally:
        proc.kill()
        proc.wait(5)
        rx.shutdown()


def test_a_killed_client_leaves_no_task_behind() -> None:
    """The same, seen from inside the hub (run in a thread here): the task is gone, not merely unforwarded."""
    hub = WebsocketHub("127.0.0.1", 0, "test hub")
    url = f"ws://127.0.0.1:{hub.listener.getsockname()[1]}/"
    loop = threading.Thread(target=hub.serve, kwargs={"poll": 0.05}, daemon=True)
    loop.start()
    proc = client_process(_KILLED_CLIENT, url)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        end = time.monotonic() + 2.0
        while len(hub.periodic) == 0 and time.monotonic() < end:
            time.sleep(0.01)
        assert len(hub.periodic) == 1
        proc.send_signal(signal.SIGKILL)
        proc.wait(5)
        end = time.monotonic() + 2.0
        while len(hub.periodic) and time.monotonic() < end:
            time.sleep(0.01)
        assert len(hub.periodic) == 0 and hub.clients == {}
    finally:
        proc.kill()
        proc.wait(5)
        hub.stop()
        loop.join(2.0)
        hub.close()


def test_canopen_sync_producer_on_the_default_bus(hub: LoopbackServer) -> None:
    rx = remote(hub.url)
    network = canopen.Network()
    network.connect(interface="remote", channel=hub.url)
    try:
        network.sync.start(PERIOD)
        syncs = _of(collect(rx, 0.5), 0x80)
        network.sync.stop()
        assert 40 <= len(syncs) <= 52, len(syncs)
        assert all(m.dlc == 0 and not m.is_extended_id for m in syncs)
        collect(rx, 0.1)
        assert _of(collect(rx, 0.2), 0x80) == []
    finally:
        network.disconnect()
        rx.shutdown()


def test_a_bad_period_is_an_error_event_and_the_client_stays(hub: LoopbackServer) -> None:
    tx, rx = remote(hub.url), remote(hub.url)
    try:
        tx.send_periodic(_msg(0x140), 1e-6)
        with pytest.raises(RemoteError, match="period must be at least"):
            tx.recv(2.0)
        tx.send(_msg(0x141))
        assert [m.arbitration_id for m in drain(rx, 0.3)] == [0x141]
    finally:
        tx.shutdown()
        rx.shutdown()
