"""``receive_own_messages``: a client that asks gets its own frames back, in the bus order everyone else sees.

Real server processes (the hub, and python-can-remote's stock server), stock clients, two senders at once.
"""

from __future__ import annotations

import time

import can
import pytest

from flexrt.bus.loopback import LoopbackServer
from tests.bus.clients import client_process, drain, remote

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

N = 400  # frames per sender
GAP = 0.0005  # [s] between one sender's frames: ~0.2 s of sending each, overlapping

_OTHER_SENDER = f"""
import sys, time, can
bus = can.Bus(interface="remote", channel=sys.argv[1])
print("ready", flush=True)
time.sleep(0.05)
for i in range({N}):
    bus.send(can.Message(arbitration_id=0x200, data=i.to_bytes(2, "big"), is_extended_id=False))
    time.sleep({GAP})
bus.shutdown()
"""


def _key(m: can.Message) -> tuple[int, bytes, float]:
    return m.arbitration_id, bytes(m.data), m.timestamp


@pytest.mark.parametrize("stock", [False, True], ids=["hub", "stock"])
def test_own_frames_come_back_in_the_order_a_listener_sees(stock: bool) -> None:
    with LoopbackServer(stock=stock) as srv:
        me, listener = remote(srv.url, receive_own_messages=True), remote(srv.url)
        other = client_process(_OTHER_SENDER, srv.url)
        try:
            assert other.stdout is not None and other.stdout.readline().strip() == "ready"
            for i in range(N):
                me.send(can.Message(arbitration_id=0x100, data=i.to_bytes(2, "big"), is_extended_id=False))
                time.sleep(GAP)
            assert other.wait(20) == 0
            mine, heard = drain(me, 0.5), drain(listener, 0.5)
        finally:
            other.kill()
            me.shutdown()
            listener.shutdown()
    ids = [m.arbitration_id for m in heard]
    assert ids.count(0x100) == N and ids.count(0x200) == N
    switches = sum(a != b for a, b in zip(ids, ids[1:], strict=False))
    assert switches > N // 4, f"the two senders did not overlap ({switches} switches)"
    assert [_key(m) for m in mine] == [_key(m) for m in heard]  # same frames, same order, same stamps


def test_no_own_frames_by_default() -> None:
    with LoopbackServer() as srv:
        me, listener = remote(srv.url), remote(srv.url)
        try:
            me.send(can.Message(arbitration_id=0x100, data=b"\x01", is_extended_id=False))
            assert [m.arbitration_id for m in drain(listener, 0.3)] == [0x100]
            assert drain(me, 0.3) == []
        finally:
            me.shutdown()
            listener.shutdown()


def test_periodic_frames_come_back_too() -> None:
    with LoopbackServer() as srv:
        me, listener = remote(srv.url, receive_own_messages=True), remote(srv.url)
        try:
            me.send_periodic(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False), 0.01, duration=0.1)
            mine, heard = drain(me, 0.4), drain(listener, 0.4)
            assert len(heard) >= 5 and [_key(m) for m in mine] == [_key(m) for m in heard]
        finally:
            me.shutdown()
            listener.shutdown()
