"""Bring-up over SDO/NMT against a canopen LocalNode drive on the virtual bus: success and each failing step."""

from __future__ import annotations

import itertools
import struct
import time

import can
import pytest

from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig
from flexrt.errors import BringUpError
from flexrt.master.bringup import MASTER_NODE_ID, DriveSession, bringup_filters
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c
from flexrt.protocol.cia301 import mapping
from tests.support.config import make_config
from tests.support.fakedrive import FakeDrive, Knobs

_channels = itertools.count()


def session_for(knobs: Knobs | None = None, **hil: object):
    cfg = make_config(drive={"pdo_layout": "standard"}, hil=hil)
    channel = f"bringup-{next(_channels)}"
    drive = FakeDrive(cfg, channel, knobs=knobs)
    sniffer = can.Bus(interface="virtual", channel=channel)
    session = DriveSession(cfg, open_bus(BusConfig("virtual", channel), bringup_filters(1)))
    return cfg, drive, session, sniffer


@pytest.fixture
def make():
    made = []

    def factory(knobs: Knobs | None = None, **hil: object):
        parts = session_for(knobs, **hil)
        made.append(parts)
        return parts

    yield factory
    for _, drive, session, sniffer in made:
        session.close()
        drive.close()
        sniffer.shutdown()


def u32(drive: FakeDrive, index: int, sub: int) -> int:
    data = drive.written(index, sub)
    assert data is not None, f"0x{index:04X}:{sub} not written"
    return struct.unpack("<I", data.ljust(4, b"\0"))[0]


def test_bringup_writes_the_protocol_and_starts_the_node(make) -> None:
    cfg, drive, session, sniffer = make()
    info = session.bring_up()
    assert info.rated_torque_mNm == 1000 and info.link_counts_per_rev == 2**17
    assert u32(drive, 0x1400, 1) == 0x201 and u32(drive, 0x1400, 2) & 0xFF == 1
    assert [u32(drive, 0x1600, i) for i in range(3)] == [2, mapping(0x6040, 0, 16), mapping(0x6071, 0, 16)]
    assert [u32(drive, 0x1800 + n, 1) for n in range(3)] == [0x181, 0x281, 0x381]
    assert all(u32(drive, 0x1800 + n, 2) & 0xFF == 1 for n in range(3))
    assert u32(drive, 0x1A00, 0) & 0xFF == 3 and u32(drive, 0x1A02, 1) == mapping(0x60E4, 1, 32)
    assert u32(drive, 0x1006, 0) == 1000
    assert u32(drive, 0x1017, 0) & 0xFFFF == cfg.drive.heartbeat_ms
    assert u32(drive, 0x1016, 1) == (MASTER_NODE_ID << 16) | cfg.drive.heartbeat_timeout_ms
    assert drive.written(c.OD_MODES, 0) == bytes([10])
    time.sleep(0.05)
    assert drive.nmt == cia301.HB_OPERATIONAL
    frames = []
    while (m := sniffer.recv(0.0)) is not None:
        frames.append(m)
    nmt = [bytes(m.data) for m in frames if m.arbitration_id == 0]
    assert nmt[0] == bytes([cia301.NMT_RESET_COMM, 1]) and nmt[-1] == bytes([cia301.NMT_START, 1])
    # the master heartbeat runs (0x700 + master id), and never SYNC or RPDO during bring-up
    time.sleep(0.25)
    while (m := sniffer.recv(0.0)) is not None:
        frames.append(m)
    ids = {m.arbitration_id for m in frames}
    assert 0x700 + MASTER_NODE_ID in ids and cia301.SYNC_ID not in ids and 0x201 not in ids
    session.close()
    time.sleep(0.05)
    assert drive.nmt == cia301.HB_PRE_OPERATIONAL


@pytest.mark.parametrize("knobs, message", [
    (Knobs(device_type=0x00020191), r"bring-up step 'read 0x1000 device type': not a CiA 402 drive: "
                                    r"device type 0x00020191 \(profile 401, expected 402\)"),
    (Knobs(supported_modes=0x0000007F), r"bring-up step 'read 0x6502 supported modes': cyclic synchronous "
                                        r"torque not supported \(0x6502 = 0x0000007F, bit 9 clear\)"),
    (Knobs(rated_torque_mNm=2000), r"bring-up step 'read 0x6076 rated torque': rated torque 2000 mN m, "
                                   r"configured drive.rated_torque_mNm = 1000 \(the torque scale must equal 0x6076\)"),
    (Knobs(bootup=False), r"bring-up step 'wait for boot-up': no boot-up from node 1 within 0.5 s"),
])
def test_bringup_failures_name_the_step(make, knobs: Knobs, message: str) -> None:
    _, _, session, _ = make(knobs)
    with pytest.raises(BringUpError, match=message):
        session.bring_up()


def test_bringup_identity_mismatch(make) -> None:
    _, drive, session, _ = make(Knobs(extra={(cia301.OD_IDENTITY, 1): 0x1234}))
    with pytest.raises(BringUpError, match=r"'read 0x1018 identity': vendor/product 0x00001234/"):
        session.bring_up()


def test_bringup_sdo_timeout_message(make) -> None:
    _, drive, session, _ = make(sdo_timeout=0.1)
    drive.network.unsubscribe(0x601)  # the drive stops answering SDO (boot-up still comes)
    with pytest.raises(BringUpError, match=r"bring-up step 'read 0x1000 device type': SDO timeout after 0.1 s"):
        session.bring_up()


def test_our_object_dictionary_matches_the_emulator_eds() -> None:
    """If the emulator's EDS exists, every object bring-up touches is in it with the same data type."""
    from pathlib import Path

    import canopen

    from flexrt.protocol.objects import expected_od

    eds = Path(__file__).resolve().parents[2] / "emulator" / "flexrt_drive.eds"
    if not eds.exists():
        pytest.skip("emulator/flexrt_drive.eds not there yet")
    theirs = canopen.import_od(str(eds), 1)
    for obj in expected_od().values():
        members = obj.values() if hasattr(obj, "values") else [obj]
        for var in members:
            other = theirs.get(var.index)
            assert other is not None, f"0x{var.index:04X} missing in the EDS"
            if not isinstance(other, canopen.objectdictionary.ODVariable):
                if var.subindex == 0:
                    continue
                assert var.subindex in other, f"0x{var.index:04X}:{var.subindex} missing in the EDS"
                other = other[var.subindex]
            assert other.data_type == var.data_type, f"0x{var.index:04X}:{var.subindex} type differs"
