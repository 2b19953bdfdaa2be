"""EDS and SDO server of the emulated drive, against canopen's RemoteNode as master."""

from __future__ import annotations

import configparser

import can
import canopen
import pytest
from canopen.sdo import SdoAbortedError

from emulator import EDS_PATH
from emulator.drive import DriveNode
from flexrt.errors import ConfigError
from flexrt.protocol import cia402
from tests.support.config import make_config
from tests.support.drive import Bench


def test_eds_loads_and_has_the_profile_objects() -> None:
    od = canopen.import_od(str(EDS_PATH), 5)
    for index in (0x1000, 0x1001, 0x1006, 0x1016, 0x1017, 0x1018, 0x1400, 0x1600, 0x1800, 0x1801, 0x1802,
                  0x1A00, 0x1A01, 0x1A02, 0x6007, 0x603F, 0x6040, 0x6041, 0x605A, 0x6060, 0x6061, 0x6064,
                  0x606C, 0x6071, 0x6072, 0x6076, 0x6077, 0x6087, 0x608F, 0x60E4, 0x60E6, 0x60EB, 0x6502):
        assert index in od, hex(index)
    assert od[0x1000].default == cia402.DEVICE_TYPE_402
    assert od[0x6502].default & cia402.SUPPORTED_MODES_CST_BIT
    # predefined connection set for node 5, transmission type 1
    assert [od[i][1].default for i in (0x1800, 0x1801, 0x1802, 0x1400)] == [0x185, 0x285, 0x385, 0x205]
    assert all(od[i][2].default == 1 for i in (0x1800, 0x1801, 0x1802, 0x1400))

    def mapping(i: int) -> list[int]:
        return [od[i][s].default for s in range(1, od[i][0].default + 1)]

    assert mapping(0x1A00) == [0x60410010, 0x60770010, 0x60610008]
    assert mapping(0x1A01) == [0x60640020, 0x606C0020]
    assert mapping(0x1A02) == [0x60E40120]
    assert mapping(0x1600) == [0x60400010, 0x60710010]
    assert od[0x6071].data_type == canopen.objectdictionary.INTEGER16
    assert od[0x6072].data_type == canopen.objectdictionary.UNSIGNED16
    assert od[0x60E4][1].data_type == canopen.objectdictionary.INTEGER32


def test_eds_sections_list_every_object() -> None:
    eds = configparser.RawConfigParser()
    eds.optionxform = str  # type: ignore[assignment,method-assign]
    eds.read(EDS_PATH)
    for section in ("FileInfo", "DeviceInfo", "MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        assert eds.has_section(section)
    listed = set()
    for section in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        n = int(eds.get(section, "SupportedObjects"))
        listed |= {int(eds.get(section, str(i)), 0) for i in range(1, n + 1)}
    objects = {int(s, 16) for s in eds.sections() if len(s) == 4}
    assert listed == objects
    assert {0x1000, 0x1001, 0x1018} == {int(eds.get("MandatoryObjects", str(i)), 0) for i in (1, 2, 3)}


def test_sdo_reads_return_the_configured_drive() -> None:
    cfg = make_config(drive={"rated_torque_mNm": 250, "link_counts_per_rev": 2**20, "motor_counts_per_rev": 4096,
                              "max_torque_permille": 1500, "vendor_id": 0x1234, "product_code": 0x42,
                              "heartbeat_ms": 50, "node_id": 7})
    with Bench(cfg) as b:
        b.start()
        node = b.node
        with b.serving():
            assert node.sdo[0x1000].raw == 0x00020192
            assert node.sdo[0x1000].raw & 0xFFFF == 402
            assert node.sdo[0x1018][1].raw == 0x1234
            assert node.sdo[0x1018][2].raw == 0x42
            assert node.sdo[0x1018][3].raw == 0x00010000
            assert node.sdo[0x1018][4].raw == 1
            assert node.sdo[0x6502].raw & (1 << 9)
            assert node.sdo[0x6076].raw == 250
            assert node.sdo[0x6072].raw == 1500
            assert node.sdo[0x608F][1].raw == 4096 and node.sdo[0x608F][2].raw == 1
            assert node.sdo[0x60E6][1].raw == 2**20 and node.sdo[0x60EB][1].raw == 1
            assert node.sdo[0x1017].raw == 50
            assert node.sdo[0x6061].raw == cia402.MODE_CST
            assert node.sdo[0x6041].raw == 0x0240  # switch on disabled, remote
            assert node.sdo[0x1008].raw == "flexrt emulated CiA 402 drive"  # segmented upload


def test_sdo_writes_and_aborts() -> None:
    with Bench() as b:
        b.start()
        node = b.node
        with b.serving():
            node.sdo[0x6072].raw = 300
            assert node.sdo[0x6072].raw == 300
            node.sdo[0x1006].raw = 1000
            assert node.sdo[0x1006].raw == 1000
            node.sdo[0x6007].raw = 2
            assert node.sdo[0x6007].raw == 2
            node.sdo[0x6060].raw = cia402.MODE_CST
            assert node.sdo[0x6061].raw == cia402.MODE_CST
            with pytest.raises(SdoAbortedError) as e:
                node.sdo[0x6060].raw = 8  # CSP: not supported
            assert e.value.code == 0x06090030
            with pytest.raises(SdoAbortedError) as e:
                node.sdo[0x6076].raw = 5  # read only
            assert e.value.code == 0x06010002
            with pytest.raises(SdoAbortedError) as e:
                node.sdo[0x6007].raw = 7
            assert e.value.code == 0x06090031  # above the EDS HighLimit 3
            with pytest.raises(SdoAbortedError):
                node.sdo.upload(0x6099, 0)  # no such object
            node.sdo[0x6040].raw = cia402.CW_SHUTDOWN  # controlword over SDO acts at once
            assert node.sdo[0x6041].raw & 0x6F == 0x21
    assert b.drive.torque.max_permille == 300


def test_sdo_request_with_short_frame_is_ignored() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.master.send(0x600 + b.node_id, b"\x40")
        assert b.master.step() == []
        assert b.drive.counters.ignored_frames == 1


def test_overrides_are_served_and_survive_nmt_resets() -> None:
    """``overrides`` play a drive that differs from the configuration: start-up values over the config's, restored
    by reset communication (0x1000..0x1FFF) and reset node (all) like them."""
    overrides = {(0x1000, 0): 0x00020191, (0x1018, 1): 0x1234, (0x6076, 0): 2000, (0x6502, 0): 0x7F,
                 (0x6072, 0): 500}
    with Bench(overrides=overrides) as b:
        b.start()
        with b.serving():
            for command in (None, "RESET COMMUNICATION", "RESET"):
                if command is not None:
                    b.node.sdo[0x6072].raw = 100
                    b.node.nmt.state = command
                    b.node.nmt.wait_for_bootup(2.0)
                assert b.node.sdo[0x1000].raw == 0x00020191
                assert b.node.sdo[0x1018][1].raw == 0x1234 and b.node.sdo[0x1018][2].raw == b.cfg.drive.product_code
                assert b.node.sdo[0x6076].raw == 2000 and b.node.sdo[0x6502].raw == 0x7F
                assert b.node.sdo[0x6072].raw == (100 if command == "RESET COMMUNICATION" else 500)
    assert b.drive.torque.max_permille == 500  # an object the drive acts on takes effect
    assert b.drive.scaling.rated_torque == b.cfg.drive.rated_torque_mNm / 1000.0  # the torque scale stays the config's


@pytest.mark.parametrize("overrides, message", [
    ({(0x6041, 0): 0x27}, r"start-up value 0x6041:00: computed by the drive"),
    ({(0x2000, 1): 5}, r"start-up value 0x2000:01: computed by the drive"),
    ({(0x6099, 0): 1}, r"start-up value 0x6099:00: no such object in flexrt_drive.eds"),
    ({(0x1018, 9): 1}, r"start-up value 0x1018:09: no such object"),
    ({(0x6072, 0): 70000}, r"start-up value 0x6072:00: 70000 does not fit its data type"),
])
def test_overrides_that_cannot_be_preset_are_config_errors(overrides: dict, message: str) -> None:
    bus = can.Bus(interface="virtual", channel="od-overrides")
    try:
        with pytest.raises(ConfigError, match=message):
            DriveNode(make_config(), bus, overrides=overrides)
    finally:
        bus.shutdown()


def test_drive_that_does_not_answer_sdo() -> None:
    """``sdo=False``: requests are ignored and counted, NMT and PDOs work as ever."""
    with Bench(canopen_master=False, sdo=False) as b:
        b.start()
        b.master.send(0x600 + b.node_id, bytes([0x40, 0x00, 0x10, 0, 0, 0, 0, 0]))
        assert b.master.step() == []
        assert b.drive.counters.ignored_frames == 1 and b.drive.counters.sdo_requests == 0
        b.master.nmt(0x01)
        assert [m.arbitration_id for m in b.master.cycle(0, 0)] == [0x181, 0x281, 0x381]
