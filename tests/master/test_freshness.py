"""Sample freshness and foreign traffic: the loop uses a sample only if it follows its own SYNC in bus order, and a
frame on its own COB-IDs that it did not send stops it within a cycle or two, with the stop sequence winning.

Lockstep with the real emulated drive (:class:`tests.master.test_loop_lockstep.Rig`). Each foreign-traffic case runs
on a bus that marks the loop's echoes (``is_rx`` False: socketcan, virtual) and on one that does not (the
embedded hub), where the echoes are told from foreign frames by count.
"""

from __future__ import annotations

import dataclasses
import time

import can
import numpy as np
import pytest

from flexrt.config import load_config
from flexrt.control.runtime import build_control_step
from flexrt.errors import SafetyStop
from flexrt.master.records import FLAG_LATE_FRAME, FLAG_MISSED, FLAG_STOPPING
from flexrt.protocol import cia301, cia402, codec
from tests.support.config import ROOT, make_config
from tests.support.lockstep import drain, rpdos
from tests.support.rig import Rig, at

TPDO1 = cia301.TPDO1_BASE + 1
RPDO1 = cia301.RPDO1_BASE + 1
STALE_COUNTS = 123_457  # a link position no drive of these tests reaches (~5.9 rad at 2^17 counts/rev)
INTRUSION = 50  # the SYNC number from which the second node acts (control runs from about SYNC 5)


def long_run() -> dict:
    return {"supervision": {"max_missed": 10_000, "max_following_error": None}}


def test_a_tpdo_ahead_of_the_sync_on_the_bus_is_never_this_cycles_sample(rig_factory) -> None:
    """A drive's late answer that reaches the bus just before this cycle's SYNC, stamped after the loop read the
    clock for its SYNC (the race the receive stamps alone cannot see: here even stamped 10 ms in the future), is
    refused: the sample starts at the SYNC's echo."""
    rig: Rig = rig_factory(make_config(**long_run()), duration=0.2)
    stale = codec.TPDO_COMPACT.pack(0x1237, STALE_COUNTS, 0)
    rig.pre.append(lambda n: rig.send(TPDO1, stale, timestamp=time.time() + 0.01) if n % 7 == 0 else None)
    rig.loop.run(rig.timer)
    rec = rig.loop.records
    y_stale = rig.loop.cycle.scaling.link_rad(STALE_COUNTS)
    assert not np.any(np.isclose(rec.y[: rec.n], y_stale))  # never used
    refused = [n - 1 for n in range(7, rig.syncs + 1, 7) if n - 1 < rec.n and not rec.flags[n - 1] & FLAG_STOPPING]
    assert len(refused) > 20
    assert all(rec.flags[i] & FLAG_LATE_FRAME for i in refused)  # counted as late, in the cycle it came
    assert rig.loop.late_frames >= len(refused)
    assert rig.loop.missed == 0  # and the drive's own answer after the SYNC was used


@pytest.mark.parametrize("marks_own", [True, False], ids=["marked-echo", "hub-echo"])
def test_a_foreign_rpdo1_stops_within_three_cycles_and_the_stop_sequence_wins(rig_factory, marks_own: bool) -> None:
    """A second node commands the drive (controlword 0x0F, +rated torque) on every SYNC from INTRUSION on: the loop
    stops within 3 cycles naming it, with quick stop and torque 0 at once, then NMT pre-operational; the drive
    ends at torque 0 and takes no RPDO any more."""
    rig: Rig = rig_factory(make_config(**long_run()), duration=1.0, marks_own=marks_own)
    intruder = codec.RPDO1.pack(cia402.CW_ENABLE_OPERATION, 1000)
    rig.after.append(lambda n: rig.send(RPDO1, intruder) if n >= INTRUSION else None)
    with pytest.raises(SafetyStop, match=r"foreign traffic: an RPDO1 frame \(0x201, data 0f00e803\) this "
                                         r"controller did not send: another node is commanding the drive"):
        rig.loop.run(rig.timer)
    stopped = rig.stopped_row()
    assert stopped - (INTRUSION - 1) <= 3
    own = [m for m in rig.frames() if not (m.arbitration_id == RPDO1 and bytes(m.data) == intruder)]
    cmds = rpdos(own)
    assert cmds[-1] == (cia402.CW_QUICK_STOP, 0)  # the stop's only RPDO: quick stop, torque 0
    assert own[-1].arbitration_id == cia301.NMT_ID  # then NMT pre-operational
    assert bytes(own[-1].data) == codec.NMT.pack(cia301.NMT_PRE_OPERATIONAL, 1)
    for _ in range(5):  # the intruder goes on; the drive no longer takes its RPDOs
        rig.send(RPDO1, intruder)
        rig.send(cia301.SYNC_ID, b"")
        rig._on_sync()
    assert rig.drive.applied_torque == 0.0
    assert not rig.drive.nmt.operational


@pytest.mark.parametrize("marks_own", [True, False], ids=["marked-echo", "hub-echo"])
def test_a_second_sync_producer_stops_within_three_cycles(rig_factory, marks_own: bool) -> None:
    rig: Rig = rig_factory(make_config(**long_run()), duration=1.0, marks_own=marks_own)
    rig.after.append(lambda n: rig.send(cia301.SYNC_ID, b"") if n >= INTRUSION else None)
    with pytest.raises(SafetyStop, match=r"foreign traffic: a SYNC this controller did not send \(data -\): a "
                                         r"second SYNC producer on the bus"):
        rig.loop.run(rig.timer)
    assert rig.stopped_row() - (INTRUSION - 1) <= 3


@pytest.mark.parametrize(("cob_id", "data", "what"), [
    (cia301.NMT_ID, codec.NMT.pack(cia301.NMT_PRE_OPERATIONAL, 1), r"an NMT command this controller did not send"),
    (cia301.NMT_ID, codec.NMT.pack(cia301.NMT_RESET_NODE, 0), r"an NMT command this controller did not send"),
    (cia301.SDO_RX_BASE + 1, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]), r"SDO traffic on the drive's channel "
                                                                       r"\(0x601"),
])
@pytest.mark.parametrize("marks_own", [True, False], ids=["marked-echo", "hub-echo"])
def test_nmt_or_sdo_traffic_to_the_drive_during_control_stops(rig_factory, marks_own: bool, cob_id: int,
                                                               data: bytes, what: str) -> None:
    rig: Rig = rig_factory(make_config(**long_run()), duration=1.0, marks_own=marks_own)
    rig.after.append(at(INTRUSION, lambda: rig.send(cob_id, data)))
    with pytest.raises(SafetyStop, match="foreign traffic: " + what):
        rig.loop.run(rig.timer)
    assert rig.stopped_row() - (INTRUSION - 1) <= 3


def test_torque_actual_off_the_command_for_three_cycles_stops(rig_factory) -> None:
    """The drive limits its torque far below what the loop commands (its 0x6072 at 0.5 % of rated, the loop not
    knowing): the torque actual disagrees beyond supervision.torque_actual_band, and after
    supervision.torque_actual_cycles (3) control cycles in a row the loop stops."""
    rig: Rig = rig_factory(make_config(**long_run()), duration=1.0)
    rig.drive.torque.max_permille = 5
    with pytest.raises(SafetyStop, match=r"torque actual [+-]0\.005 N m disagrees with the command .* by more than "
                                         r"supervision.torque_actual_band 0.1 N m for 3 cycles"):
        rig.loop.run(rig.timer)
    assert rig.loop.cycle.guards.torque.mismatches == 3
    assert rpdos(rig.frames())[-1] == (cia402.CW_QUICK_STOP, 0)


def test_torque_actual_following_the_command_never_stops(rig_factory) -> None:
    """The watchdog's normal path: a whole run in which the drive follows every command."""
    rig: Rig = rig_factory(make_config(**long_run()), duration=0.5)
    result = rig.loop.run(rig.timer)
    assert result.completed
    assert rig.loop.cycle.guards.torque.mismatches == 0
    assert max(abs(t) for _, t in rpdos(rig.frames())) > 150  # the band (100 per-mille) was exercised


def test_foreign_frames_before_the_loop_starts_are_not_its_business(rig_factory) -> None:
    """The bring-up's own SDO and NMT traffic is queued on the loop's bus before the loop starts: dropped."""
    rig: Rig = rig_factory(make_config(**long_run()), duration=0.1)
    rig.send(cia301.SDO_TX_BASE + 1, bytes([0x4B, 0x41, 0x60, 0, 0x37, 0x02, 0, 0]))  # an SDO answer
    rig.send(cia301.NMT_ID, codec.NMT.pack(cia301.NMT_START, 1))
    assert rig.loop.run(rig.timer).completed


def test_a_bus_that_echoes_nothing_falls_back_to_receive_stamps_and_says_so(rig_factory) -> None:
    """Filters that keep the echoes out act like a bus without receive_own_messages: after 3 SYNCs without an
    echo the loop compares receive stamps instead, says so in a note, and any frame on its COB-IDs is foreign."""
    from flexrt.bus.resolve import exact_filters
    rig: Rig = rig_factory(make_config(**long_run()), duration=0.3,
                           can_filters=exact_filters([TPDO1, cia301.EMCY_BASE + 1, cia301.HEARTBEAT_BASE + 1]))
    assert rig.loop.run(rig.timer).completed
    assert "receive stamps only" in rig.loop.cycle.inbox.note
    assert rig.loop.cycle.inbox.own.marks_own


def test_the_intruders_frame_is_named_even_when_taken_for_an_echo_first() -> None:
    """Hub-style count: a foreign SYNC that comes while the loop's own echo is outstanding is taken for it; the
    real echo then has none outstanding and is the one reported."""
    from flexrt.master.cycle.ownframes import OwnFrames
    own = OwnFrames(1)
    own.sent(cia301.SYNC_ID)
    sync = can.Message(arbitration_id=cia301.SYNC_ID, data=b"", is_extended_id=False, is_rx=True)
    assert own.own(sync)  # the intruder's, taken for the echo
    assert not own.own(sync)  # the real echo: nothing outstanding
    assert own.foreign == 1


def test_a_late_echo_and_answer_are_the_last_cycles_not_the_next(rig_factory) -> None:
    """The bus (the hub) stalls after a SYNC: its echo and the drive's answer reach the loop only after the deadline,
    before the next cycle's SYNC. That late echo must not start the next cycle's sample (it is the echo of the
    last SYNC, not of this one): the late answer is refused, the next cycle takes its own sample after its own
    SYNC. Before the fix each such stall made every following cycle use the previous SYNC's sample for good."""
    rig: Rig = rig_factory(make_config(**long_run()), duration=0.3, marks_own=False)
    stalls = {60, 120, 200}
    rig.pre.append(lambda n: setattr(rig.loop_bus, "stall_next", True) if n in stalls else None)
    rig.loop.run(rig.timer)
    rec = rig.loop.records
    for n in stalls:
        assert rec.flags[n - 1] & FLAG_MISSED  # the stalled cycle: no sample by its deadline
        assert rec.flags[n] & FLAG_LATE_FRAME and not rec.flags[n] & FLAG_MISSED  # the late answer refused
    control = np.flatnonzero((rec.k[: rec.n] >= 0) & ~(rec.flags[: rec.n] & FLAG_STOPPING).astype(bool))
    assert rig.loop.missed == len(stalls)  # one miss per stall, not a cycle late for good
    assert np.all(np.isfinite(rec.sample_to_command_us[control][~(rec.flags[control] & FLAG_MISSED).astype(bool)]))


@pytest.mark.parametrize("age", [2, 4])
def test_a_lagging_drives_answer_to_an_earlier_sync_is_refused_by_its_torque_actual(age: int) -> None:
    """A drive lags: it answers neither SYNC n nor n + 1 in time, and its answer to the earlier SYNC n + 1 - age
    lands after SYNC n + 1's echo, where bus order alone takes it for this cycle's (seen on a loaded bench: 2 such
    samples, 1 and 3 periods old, in five 20 s runs). After the missed cycle the sample is suspect, and its torque
    actual is exactly that earlier SYNC's torque, not this one's: it is refused (late, missed) and never used."""
    cfg = load_config(ROOT / "config" / "default.yaml")  # design A: the torque changes from one SYNC to the next
    cfg = dataclasses.replace(cfg, supervision=dataclasses.replace(cfg.supervision, max_missed=1000,
                                                                       max_following_error=None))
    rig = Rig(cfg, duration=2.2, step=build_control_step(cfg, cfg.hil_controller()))
    lags = (800, 1400, 2000)
    answers: dict[int, bytes] = {}

    def keep(n: int) -> None:  # the drive's own answer to SYNC n, as the bus carried it
        for m in drain(rig.sniffer):
            if m.arbitration_id == TPDO1:
                answers[n] = bytes(m.data)

    def late(n: int) -> None:
        if n - 1 in lags:
            rig.send(TPDO1, answers[n - age])

    rig.after.extend([keep, late])
    rig.lost_syncs = {m for n in lags for m in (n, n + 1)}
    try:
        rig.loop.run(rig.timer)
        rec = rig.loop.records
        for n in lags:
            row = n  # the cycle of SYNC n + 1 (row = SYNC number - 1)
            stale_y = rig.loop.cycle.scaling.link_rad(codec.TPDO_COMPACT.unpack(answers[n - age])[1])
            assert rec.flags[row] & FLAG_LATE_FRAME and rec.flags[row] & FLAG_MISSED, (n, rec.flags[row])
            assert not np.isclose(rec.y[row], stale_y) or not np.isfinite(rec.y[row])
        assert rig.loop.cycle.guards.refused_stale == len(lags)  # those, and no other sample of the run
    finally:
        rig.close()
