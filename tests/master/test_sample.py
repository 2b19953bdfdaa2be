"""The sample assembler on its own: TPDO order, stale and late frames, DLC, in both PDO layouts (no bus)."""

from __future__ import annotations

from flexrt.master import pdomap
from flexrt.master.cycle.sample import SampleAssembler
from flexrt.master.records import FLAG_BAD_FRAME, FLAG_LATE_FRAME
from flexrt.protocol import codec

SYNC_AT = 1000.0  # host time [s] of this cycle's SYNC
AFTER = SYNC_AT + 1e-4  # a frame received after it
TP1, TP2, TP3 = 0x181, 0x281, 0x381


def started(layout: str) -> SampleAssembler:
    s = SampleAssembler(1, layout)
    s.reset()
    s.start(SYNC_AT)
    return s


def le(value: int, size: int, signed: bool = True) -> bytes:
    return value.to_bytes(size, "little", signed=signed)


def test_compact_one_frame_is_the_sample_with_signed_torque() -> None:
    s = started("compact")
    assert s.cob_ids == (TP1,) and not s.has_motor and not s.complete
    # statusword u16, link position i32, torque actual i16 (pdomap), spelled out byte by byte
    assert s.offer(TP1, le(0x1237, 2, False) + le(-123456, 4) + le(-250, 2), AFTER) == 0
    assert s.complete
    v = s.values
    assert (v[pdomap.SW], v[pdomap.Q2], v[pdomap.TQ]) == (0x1237, -123456, -250)


def test_standard_sample_is_tpdo1_2_3_in_order() -> None:
    s = started("standard")
    assert s.cob_ids == (TP1, TP2, TP3) and s.has_motor
    assert s.offer(TP1, codec.TPDO1.pack(0x1237, -7, 10), AFTER) == 0
    assert s.offer(TP2, codec.TPDO2.pack(11, -12), AFTER) == 0
    assert not s.complete
    assert s.offer(TP3, codec.TPDO3.pack(-13), AFTER) == 0
    assert s.complete
    v = s.values
    assert (v[pdomap.SW], v[pdomap.TQ], v[pdomap.MODE], v[pdomap.Q1], v[pdomap.DQ1], v[pdomap.Q2]) == (
        0x1237, -7, 10, 11, -12, -13)


def test_a_later_tpdo_without_its_predecessors_is_late_and_not_used() -> None:
    s = started("standard")
    assert s.offer(TP3, codec.TPDO3.pack(99), AFTER) == FLAG_LATE_FRAME  # an earlier cycle's tail
    assert s.offer(TP1, codec.TPDO1.pack(0x1237, 0, 10), AFTER) == 0
    assert s.offer(TP3, codec.TPDO3.pack(99), AFTER) == FLAG_LATE_FRAME  # TPDO2 missing
    assert s.values[pdomap.Q2] == 0 and not s.complete


def test_a_second_tpdo1_restarts_the_sample() -> None:
    s = started("standard")
    s.offer(TP1, codec.TPDO1.pack(0x1111, 1, 10), AFTER)
    s.offer(TP2, codec.TPDO2.pack(1, 1), AFTER)
    assert s.offer(TP1, codec.TPDO1.pack(0x2222, 2, 10), AFTER) == FLAG_LATE_FRAME  # counted, but used
    assert s.offer(TP2, codec.TPDO2.pack(2, 2), AFTER) == 0
    assert s.offer(TP3, codec.TPDO3.pack(2), AFTER) == 0
    assert s.complete and s.values[pdomap.SW] == 0x2222
    c = started("compact")
    c.offer(TP1, codec.TPDO_COMPACT.pack(0x1111, 1, 1), AFTER)
    assert c.offer(TP1, codec.TPDO_COMPACT.pack(0x2222, 2, 2), AFTER) == FLAG_LATE_FRAME
    assert c.complete and c.values[pdomap.Q2] == 2


def test_a_frame_stamped_before_the_sync_is_stale_whenever_it_arrives() -> None:
    for layout, payload in (("compact", codec.TPDO_COMPACT.pack(0x1237, 5, -3)),
                            ("standard", codec.TPDO1.pack(0x1237, -3, 10))):
        s = started(layout)
        assert s.offer(TP1, payload, SYNC_AT - 1e-4) == FLAG_LATE_FRAME
        assert not s.complete and s.values[pdomap.SW] == 0
        assert s.offer(TP1, payload, AFTER) == 0  # the same frame stamped after the SYNC is this cycle's


def test_stamps_not_on_the_host_clock_are_not_compared() -> None:
    # virtual buses that keep the sender's stamp (0.0), or a clock far from time.time(): no stale verdict
    for stamp in (0.0, SYNC_AT - 5.0, SYNC_AT):
        s = started("compact")
        assert s.offer(TP1, codec.TPDO_COMPACT.pack(0x1237, 5, -3), stamp) == 0, stamp


def test_wrong_dlc_is_bad_and_not_used() -> None:
    s = started("compact")
    assert s.offer(TP1, codec.TPDO_COMPACT.pack(0x1237, 5, -3)[:4], AFTER) == FLAG_BAD_FRAME
    assert s.offer(TP1, codec.TPDO_COMPACT.pack(0x1237, 5, -3) + b"\0", AFTER) == FLAG_BAD_FRAME
    assert not s.complete
    std = started("standard")
    assert std.offer(TP1, codec.TPDO_COMPACT.pack(0x1237, 5, -3), AFTER) == FLAG_BAD_FRAME  # 8 bytes: not TPDO1's 5


def test_frames_before_the_sync_are_an_earlier_cycles_whatever_their_stamp() -> None:
    s = SampleAssembler(1, "standard")
    s.reset()
    # before start (the SYNC's echo): refused even with a stamp after the SYNC (bus order beats timestamps)
    assert s.offer(TP1, codec.TPDO1.pack(0x1237, 0, 10), AFTER) == FLAG_LATE_FRAME
    s.start(SYNC_AT)
    assert not s.complete
    assert s.offer(TP2, codec.TPDO2.pack(0, 0), AFTER) == FLAG_LATE_FRAME  # its TPDO1 went with the old cycle
    s.reset()
    assert s.offer(TP1, codec.TPDO1.pack(0x1237, 0, 10), AFTER) == FLAG_LATE_FRAME  # reset: not started again


def test_foreign_ids_are_not_the_assemblers() -> None:
    s = started("compact")
    for cob in (TP2, TP3, 0x182, 0x081, 0x701):
        assert s.offer(cob, bytes(8), AFTER) is None
    assert not s.complete
