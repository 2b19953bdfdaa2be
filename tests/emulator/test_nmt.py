"""NMT slave behaviour of the emulated drive: boot-up, heartbeat, states, resets."""

from __future__ import annotations

import can

from flexrt.protocol import cia301, codec
from tests.support.config import make_config
from tests.support.drive import Bench


def frames_on(frames: list[can.Message], cob_id: int) -> list[bytes]:
    return [bytes(m.data) for m in frames if m.arbitration_id == cob_id]


def test_bootup_on_start_and_after_reset_communication_with_canopen_master() -> None:
    with Bench() as b:
        boot = b.start()
        assert [(m.arbitration_id, bytes(m.data)) for m in boot] == [(0x701, b"\x00")]
        with b.serving():
            b.node.sdo[0x1017].raw = 20
            b.node.nmt.state = "RESET COMMUNICATION"
            b.node.nmt.wait_for_bootup(2.0)  # canopen's master sees the boot-up frame
            assert b.node.sdo[0x1017].raw == 100  # communication area restored from the config
        assert b.drive.nmt.state.value == cia301.HB_PRE_OPERATIONAL


def test_reset_node_restores_application_objects_and_boots() -> None:
    with Bench() as b:
        b.start()
        with b.serving():
            b.node.sdo[0x6072].raw = 123
            b.node.sdo[0x6040].raw = 0x06
            b.node.nmt.state = "RESET"
            b.node.nmt.wait_for_bootup(2.0)
            assert b.node.sdo[0x6072].raw == 1000
            assert b.node.sdo[0x6041].raw == 0x0240
        assert b.drive.torque.max_permille == 1000


def test_heartbeat_period_and_state_codes() -> None:
    cfg = make_config(drive={"heartbeat_ms": 10})
    with Bench(cfg, canopen_master=False) as b:
        b.start()
        hb = 0x700 + b.node_id
        beats = []
        for _ in range(35):  # 35 ms of 1 ms steps, no SYNC
            b.clock.advance(0.001)
            beats += frames_on(b.master.step(), hb)
        assert beats == [b"\x7f"] * 3
        assert frames_on(b.master.nmt(cia301.NMT_START), hb) == []
        beats = []
        for _ in range(10):
            b.clock.advance(0.001)
            beats += frames_on(b.master.step(), hb)
        assert beats == [b"\x05"]
        b.master.nmt(cia301.NMT_STOP)
        beats = []
        for _ in range(10):
            b.clock.advance(0.001)
            beats += frames_on(b.master.step(), hb)
        assert beats == [b"\x04"]


def test_heartbeat_late_poll_is_not_bursted() -> None:
    cfg = make_config(drive={"heartbeat_ms": 10})
    with Bench(cfg, canopen_master=False) as b:
        b.start()
        b.clock.advance(0.095)  # the node was not polled for 9.5 periods
        assert frames_on(b.master.step(), 0x700 + b.node_id) == [b"\x7f"]


def test_heartbeat_period_written_over_sdo() -> None:
    with Bench(make_config(drive={"heartbeat_ms": 1000})) as b:
        b.start()
        with b.serving():
            b.node.sdo[0x1017].raw = 5
        b.master.step()
        beats = []
        for _ in range(20):
            b.clock.advance(0.001)
            beats += frames_on(b.master.step(), 0x700 + b.node_id)
        assert len(beats) == 4


def test_stopped_node_ignores_sdo_and_sync_pdos_but_other_nodes_commands_are_ignored() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.master.nmt(cia301.NMT_START)
        assert b.drive.nmt.operational
        b.master.send(cia301.NMT_ID, codec.NMT.pack(cia301.NMT_STOP, b.node_id + 1))  # another node
        b.master.step()
        assert b.drive.nmt.operational
        b.master.send(cia301.NMT_ID, codec.NMT.pack(cia301.NMT_STOP, 0))  # broadcast
        b.master.step()
        assert b.drive.nmt.state.value == cia301.HB_STOPPED
        b.master.send(0x600 + b.node_id, bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0]))
        assert b.master.cycle() == []  # no SDO answer, no TPDO in stopped
        b.master.send(cia301.NMT_ID, codec.NMT.pack(cia301.NMT_PRE_OPERATIONAL, b.node_id))
        b.master.step()
        assert b.master.cycle() == []  # pre-operational: SYNC, but no PDOs
        b.master.send(cia301.NMT_ID, bytes([0x01]))  # malformed NMT
        b.master.send(cia301.NMT_ID, codec.NMT.pack(0x55, b.node_id))  # unknown command
        b.master.step()
        assert b.drive.nmt.state.value == cia301.HB_PRE_OPERATIONAL


def test_drive_without_bootup_message_still_boots_and_beats() -> None:
    """``bootup=False``: the boot-up frame is lost at power-on and after NMT resets; the node still boots to
    Pre-operational and sends its heartbeat."""
    cfg = make_config(drive={"heartbeat_ms": 10})
    with Bench(cfg, canopen_master=False, bootup=False) as b:
        hb = 0x700 + b.node_id
        assert frames_on(b.start(), hb) == []
        assert b.drive.nmt.state.value == cia301.HB_PRE_OPERATIONAL
        for command in (cia301.NMT_RESET_COMM, cia301.NMT_RESET_NODE):
            assert frames_on(b.master.nmt(command), hb) == []
            assert b.drive.nmt.state.value == cia301.HB_PRE_OPERATIONAL
        beats = []
        for _ in range(25):
            b.clock.advance(0.001)
            beats += frames_on(b.master.step(), hb)
        assert beats == [b"\x7f"] * 2
