"""Process data of the emulated drive: SYNC -> TPDO1..3, default layouts, remapping over SDO."""

from __future__ import annotations

import struct

import pytest
from canopen.sdo import SdoAbortedError

from flexrt.protocol import cia301, cia402, codec
from tests.support.drive import Bench


def test_sync_answers_tpdo1_2_3_in_order_with_default_layout() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.master.nmt(cia301.NMT_START)
        frames = b.master.cycle(0, 0)
        assert [m.arbitration_id for m in frames] == [0x181, 0x281, 0x381]
        assert [len(m.data) for m in frames] == [5, 8, 4]
        sw, tq, mode = codec.TPDO1.unpack(frames[0].data)
        assert sw & 0x4F == 0x40 and sw & cia402.SW_REMOTE
        assert (tq, mode) == (0, cia402.MODE_CST)
        frames = b.enable(torque_raw=200)
        sw, tq, mode = codec.TPDO1.unpack(frames[0].data)
        assert cia402.decode_state(sw) is cia402.DriveState.OPERATION_ENABLED
        assert tq == 200  # the torque applied from this SYNC on
        for _ in range(20):
            frames = b.master.cycle(cia402.CW_ENABLE_OPERATION, 200)
        motor, vel = codec.TPDO2.unpack(frames[1].data)
        (link,) = codec.TPDO3.unpack(frames[2].data)
        s = b.drive.scaling
        q1, _, q2, w2 = b.drive.axis.x
        assert motor == int(s.motor_counts(q2)) and motor > 0
        assert vel == round(w2 * s.counts_per_rev_motor / (2 * 3.141592653589793)) and vel > 0
        assert link == int(s.link_counts(q1))


def test_no_pdos_before_nmt_start() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        assert b.master.cycle(0, 0) == []


def test_remap_with_canopen_remote_node_changes_layouts() -> None:
    with Bench() as b:
        b.start()
        node = b.node
        with b.serving():
            node.tpdo.read()
            node.rpdo.read()
            # TPDO1: link position first, then statusword (different order, other objects)
            node.tpdo[1].clear()
            node.tpdo[1].add_variable(0x60E4, 1)
            node.tpdo[1].add_variable(0x6041)
            node.tpdo[1].trans_type = 1
            node.tpdo[1].save()
            # TPDO2: disabled (COB-ID bit 31)
            node.tpdo[2].enabled = False
            node.tpdo[2].save()
            # TPDO3: motor velocity only, every 2nd SYNC
            node.tpdo[3].clear()
            node.tpdo[3].add_variable(0x606C)
            node.tpdo[3].trans_type = 2
            node.tpdo[3].save()
            # RPDO1: target torque only; the controlword goes over SDO
            node.rpdo[1].clear()
            node.rpdo[1].add_variable(0x6071)
            node.rpdo[1].save()
            assert node.sdo[0x1A00][0].raw == 2 and node.sdo[0x1A00][1].raw == 0x60E40120
            assert node.sdo[0x1801][1].raw & (1 << 31)
            node.sdo[0x6040].raw = cia402.CW_SHUTDOWN
            node.sdo[0x6040].raw = cia402.CW_ENABLE_OPERATION
        b.master.step()
        b.master.nmt(cia301.NMT_START)
        ids = []
        for _ in range(4):
            b.clock.advance(b.drive.period)
            b.master.send(0x201, struct.pack("<h", 150))
            b.master.send(cia301.SYNC_ID)
            frames = b.master.step()
            ids.append([m.arbitration_id for m in frames])
            first = frames[0]
            assert first.arbitration_id == 0x181 and len(first.data) == 6
            link, sw = struct.unpack("<iH", first.data)
            assert cia402.decode_state(sw) is cia402.DriveState.OPERATION_ENABLED
        assert ids == [[0x181], [0x181, 0x381], [0x181], [0x181, 0x381]]
        assert b.drive.torque.applied_raw == 150  # the 2-byte RPDO1 was applied
        assert b.drive.counters.malformed_rpdos == 0
        # the old 4-byte RPDO1 is now malformed
        b.master.cycle(cia402.CW_ENABLE_OPERATION, 10)
        assert b.drive.counters.malformed_rpdos == 1


def test_mapping_rules_are_enforced() -> None:
    with Bench() as b:
        b.start()
        sdo = b.node.sdo
        with b.serving():
            with pytest.raises(SdoAbortedError) as e:
                sdo[0x1A00][1].raw = 0x60640020  # PDO still valid
            assert e.value.code == 0x06010000
            sdo[0x1800][1].raw = 0x80000181
            with pytest.raises(SdoAbortedError) as e:
                sdo[0x1A00][1].raw = 0x60640020  # sub 0 not 0
            assert e.value.code == 0x06010000
            sdo[0x1A00][0].raw = 0
            with pytest.raises(SdoAbortedError) as e:
                sdo[0x1A00][1].raw = 0x60760020  # rated torque is not mappable
            assert e.value.code == 0x06040041
            with pytest.raises(SdoAbortedError) as e:
                sdo[0x1A00][1].raw = 0x60640010  # wrong length
            assert e.value.code == 0x06040041
            for sub, entry in enumerate((0x60640020, 0x606C0020, 0x60410010), start=1):
                sdo[0x1A00][sub].raw = entry
            with pytest.raises(SdoAbortedError) as e:
                sdo[0x1A00][0].raw = 3  # 80 bits
            assert e.value.code == 0x06040042
            sdo[0x1A00][0].raw = 2
            with pytest.raises(SdoAbortedError):
                sdo[0x1600][1].raw = 0x60410010  # statusword cannot be received (and RPDO1 is valid)
            with pytest.raises(SdoAbortedError) as e:
                sdo[0x1800][2].raw = 245  # reserved transmission type
            assert e.value.code == 0x06090030
            with pytest.raises(SdoAbortedError):
                sdo[0x1800][1].raw = 0x00000701  # restricted COB-ID (heartbeat range)
            sdo[0x1800][1].raw = 0x00000190  # enable on a new COB-ID
            with pytest.raises(SdoAbortedError):
                sdo[0x1800][1].raw = 0x00000191  # changing the COB-ID of a valid PDO
        b.master.step()
        b.master.nmt(cia301.NMT_START)
        frames = b.master.cycle(0, 0)
        assert [m.arbitration_id for m in frames] == [0x190, 0x281, 0x381]
        assert len(frames[0].data) == 8


def test_pdo_parameters_are_refused_while_operational_and_layouts_stay() -> None:
    with Bench() as b:
        b.start()
        b.master.nmt(cia301.NMT_START)
        assert [m.arbitration_id for m in b.master.cycle(0, 0)] == [0x181, 0x281, 0x381]
        with b.serving():
            for index, sub, value in ((0x1802, 1, 0x80000381), (0x1800, 2, 2), (0x1A02, 0, 0), (0x1600, 1, 0)):
                with pytest.raises(SdoAbortedError) as e:
                    b.node.sdo[index][sub].raw = value
                assert e.value.code == 0x08000022, hex(index)
            assert b.node.sdo[0x1802][1].raw == 0x381
        b.master.step()
        assert [m.arbitration_id for m in b.master.cycle(0, 0)] == [0x181, 0x281, 0x381]
        b.master.nmt(cia301.NMT_PRE_OPERATIONAL)
        with b.serving():
            b.node.sdo[0x1802][1].raw = 0x80000381  # accepted in pre-operational
        b.master.step()
        b.master.nmt(cia301.NMT_START)
        assert [m.arbitration_id for m in b.master.cycle(0, 0)] == [0x181, 0x281]
