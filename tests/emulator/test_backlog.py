"""The drive never answers a SYNC once the next SYNC is already waiting, nor one it got to too late
(``emulator.reply_deadline_fraction``): each is counted in ``unanswered_syncs``, and the plant still steps on it.
A real drive samples at SYNC in hard real time and never answers a backlog of SYNCs after a stall."""

from __future__ import annotations

import time

import can

from emulator.backlog import Backlog
from flexrt.protocol import cia301, cia402
from tests.support.config import make_config
from tests.support.drive import Bench

TPDO1 = cia301.TPDO1_BASE + 1


def sync() -> can.Message:
    return can.Message(arbitration_id=cia301.SYNC_ID, data=b"", is_extended_id=False)


def enabled() -> Bench:
    """In slow motion (time scale 100: SYNCs 100 ms apart on the wall clock, reply deadline 50 ms)."""
    bench = Bench(make_config(hil={"time_scale": 100.0}, emulator={"clock": "sync"}))
    bench.start()
    bench.enable()
    return bench


def test_a_backlog_of_syncs_is_answered_once_for_the_newest() -> None:
    """Five SYNCs queued while the drive was frozen: one answer (the newest SYNC's), four counted, and the plant
    stepped on all five."""
    with enabled() as bench:
        drive, master = bench.drive, bench.master
        syncs = drive.counters.syncs
        for _ in range(5):
            master.send(cia301.SYNC_ID)
        frames = master.step()
        assert [m.arbitration_id for m in frames].count(TPDO1) == 1
        assert drive.counters.unanswered_syncs == 4
        assert drive.counters.syncs == syncs + 5


def test_a_sync_got_to_too_late_is_not_answered() -> None:
    """Handled 60 ms after it reached the bus (deadline 0.5 x 100 ms = 50 ms): no answer; handled at once:
    answered. The drive's clock is the real one here, so that the SYNC's receive stamp can be related to it."""
    with enabled() as bench:
        drive, master = bench.drive, bench.master
        drive.clock = time.monotonic
        drive.sync.stamped = True
        master.send(cia301.SYNC_ID)
        time.sleep(0.06)
        assert TPDO1 not in [m.arbitration_id for m in master.step()]
        assert drive.counters.unanswered_syncs == 1
        master.send(cia301.SYNC_ID)
        assert TPDO1 in [m.arbitration_id for m in master.step()]
        assert drive.counters.unanswered_syncs == 1
        assert drive.state is cia402.DriveState.OPERATION_ENABLED


def test_frames_read_ahead_come_out_first_and_in_order() -> None:
    channel = "backlog-order"
    tx, rx = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    try:
        ahead = Backlog(rx)
        for i in range(3):
            tx.send(can.Message(arbitration_id=0x200 + i, data=b"", is_extended_id=False))
        assert not ahead.sync_waiting()
        tx.send(sync())
        tx.send(can.Message(arbitration_id=0x300, data=b"", is_extended_id=False))
        assert ahead.sync_waiting()
        got = []
        while (m := ahead.recv(0.0)) is not None:
            got.append(m.arbitration_id)
        assert got == [0x200, 0x201, 0x202, cia301.SYNC_ID, 0x300]
    finally:
        tx.shutdown()
        rx.shutdown()

