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



def test_a_run_of_unanswered_syncs_is_said_once_when_it_ends() -> None:
    """The process's line for SYNCs too late to answer (emulator.__main__.LateRun, fed the drive's counts after each
    turn of its receive loop): a run of 3 or more is said when an answered SYNC ends it, with its length and the
    time of its last late SYNC; a shorter run is not; a run still open is said when the process ends."""
    from emulator.__main__ import LATE_LINE, LateRun

    late = LateRun()
    turns = [(1, 0), (2, 1), (3, 2), (4, 3), (5, 4), (6, 4), (7, 5), (8, 6), (9, 6), (10, 7), (11, 8), (12, 9)]
    said = [(t, line) for t, (syncs, unanswered) in enumerate(turns)
            if (line := late.update(syncs, unanswered, 100.0 + t)) is not None]
    assert said == [(5, LATE_LINE.format(n=4, end=104.0))]  # the 2-SYNC run of turns 6-7 is too short to say
    assert late.close() == LATE_LINE.format(n=3, end=111.0)  # turns 9-11, open at the end
    assert late.close() is None
    batch = LateRun()  # a turn that handled several SYNCs, some answered: the run before it ends there
    assert batch.update(3, 3, 1.0) is None and batch.update(6, 4, 2.0) == LATE_LINE.format(n=3, end=1.0)
