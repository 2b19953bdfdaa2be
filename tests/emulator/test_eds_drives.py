"""The emulated drive plays real drives' published EDS/DCF files (``../shared/drives/``) and its own.

For each file: the drive loads it with the node id as canopen does (``$NODEID`` defaults), serves a canopen
master's SDO reads of identity, 0x6502, the torque scale and the link object, sends the file's default PDOs, accepts
the CiA 301 remapping of the compact layout done as real drives want it, and then answers each SYNC with exactly
that TPDO and follows RPDO1's torque. A file without CST loads and refuses mode 10.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import can
import canopen
import pytest
from canopen import objectdictionary as odt
from canopen.sdo import SdoAbortedError

from emulator import EDS_PATH
from emulator.drive import DriveNode
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig, RunConfig
from flexrt.errors import BringUpError, ConfigError
from flexrt.master.bringup.session import DriveSession, bringup_filters
from flexrt.protocol import cia301, cia402, codec
from flexrt.protocol.cia301 import mapping
from tests.support.config import CST_DRIVES, REAL_DRIVES, drive_config, make_config, real_drive
from tests.support.drive import Bench

OWN = "flexrt_drive.eds"
ALL = (OWN, *REAL_DRIVES)
NODE = 5
S = cia402.DriveState


def config(name: str, **drive: Any) -> RunConfig:
    """The config of a drive playing file ``name`` (the emulator's own: the default config)."""
    if name == OWN:
        return make_config(drive={"node_id": NODE, **drive}, plant={"initial_state": [0.5, 0.0, 0.4, 0.0]})
    return drive_config(name, drive={"node_id": NODE, **drive}, plant={"initial_state": [0.5, 0.0, 0.4, 0.0]})


def path(name: str) -> str:
    return str(EDS_PATH if name == OWN else real_drive(name))


def write(node: canopen.RemoteNode, index: int, sub: int, value: int) -> None:
    """SDO download typed as the file says (the master's RemoteNode holds the file's dictionary)."""
    obj = node.sdo[index]
    (obj if isinstance(obj.od, odt.ODVariable) else obj[sub]).raw = value


def read(node: canopen.RemoteNode, index: int, sub: int = 0) -> int:
    obj = node.sdo[index]
    return (obj if isinstance(obj.od, odt.ODVariable) else obj[sub]).raw


def pdo_comms(od: odt.ObjectDictionary) -> list[int]:
    return sorted(i for i in od.indices if 0x1400 <= i <= 0x15FF or 0x1800 <= i <= 0x19FF)


def remap(node: canopen.RemoteNode, comm: int, entries: tuple[int, ...]) -> None:
    """CiA 301 dynamic mapping: COB-ID bit 31 set (bit 30 kept as the drive has it), sub 0 = 0, entries,
    sub 0 = n, transmission type 1, COB-ID bit 31 clear."""
    cob = read(node, comm, 1)
    write(node, comm, 1, cob | cia301.COB_INVALID)
    write(node, comm + cia301.MAP_OFFSET, 0, 0)
    for sub, entry in enumerate(entries, 1):
        write(node, comm + cia301.MAP_OFFSET, sub, entry)
    write(node, comm + cia301.MAP_OFFSET, 0, len(entries))
    write(node, comm, 2, cia301.TRANSMISSION_SYNC)
    write(node, comm, 1, cob & ~cia301.COB_INVALID)


def compact_layout(node: canopen.RemoteNode, link: tuple[int, int]) -> None:
    """Every other PDO disabled, TPDO1 = statusword, link, torque actual; RPDO1 = controlword, target torque."""
    for comm in pdo_comms(node.object_dictionary):
        cob = read(node, comm, 1)
        if comm not in (cia301.RPDO_COMM, cia301.TPDO_COMM) and not cob & cia301.COB_INVALID:
            write(node, comm, 1, cob | cia301.COB_INVALID)
    remap(node, cia301.TPDO_COMM, (mapping(cia402.OD_STATUSWORD, 0, 16), mapping(*link, 32),
                                   mapping(cia402.OD_TORQUE_ACTUAL, 0, 16)))
    remap(node, cia301.RPDO_COMM, (mapping(cia402.OD_CONTROLWORD, 0, 16), mapping(cia402.OD_TARGET_TORQUE, 0, 16)))


def pdo_frames(frames: list[can.Message]) -> list[tuple[int, int]]:
    """(COB-ID, DLC) of the PDOs among ``frames`` (heartbeats, EMCY and SDO left out)."""
    return [(m.arbitration_id, len(m.data)) for m in frames if 0x180 <= m.arbitration_id < 0x580]


@pytest.mark.parametrize("name", ALL)
def test_the_file_loads_with_its_pdo_defaults_for_the_node_id(name: str) -> None:
    """Every PDO parameter reads as canopen's import of the file for node 5 gives it (``$NODEID+0x180`` is
    0x185; a DCF's ParameterValue over its DefaultValue; a sub the file leaves empty reads 0)."""
    expected = canopen.import_od(path(name), NODE)
    with Bench(config(name)) as b:
        b.start()
        with b.serving():
            for comm in pdo_comms(expected):
                for index in (comm, comm + cia301.MAP_OFFSET):
                    for sub, var in expected[index].subindices.items():
                        want = var.value if var.value is not None else (var.default or 0)
                        assert read(b.node, index, sub) == want, f"0x{index:04X}:{sub}"
    assert len(b.drive.pdos.tpdos) == len([c for c in pdo_comms(expected) if c >= cia301.TPDO_COMM])


def test_nodeid_relative_cob_ids_follow_the_node_id() -> None:
    with Bench(config("maxon-epos4.eds")) as b:
        b.start()
        with b.serving():
            assert read(b.node, 0x1800, 1) == 0x40000185  # $NODEID+0x40000180: no RTR, valid
            assert read(b.node, 0x1801, 1) == 0xC0000285  # $NODEID+0xC0000280: not valid
            assert read(b.node, 0x1401, 1) == 0x80000305
            assert read(b.node, 0x1014) == 0x85  # EMCY COB-ID
    with Bench(config("nanotec-c5e.eds")) as b:
        b.start()
        with b.serving():
            assert read(b.node, 0x1804, 1) == 0xC0000000  # no $NODEID: as written
    with Bench(config("elmo-gold.dcf")) as b:
        b.start()
        with b.serving():
            assert read(b.node, 0x1400, 2) == 1  # ParameterValue=0x1 over DefaultValue=255


@pytest.mark.parametrize(("name", "first", "second"), [
    (OWN, [(0x185, 5), (0x285, 8), (0x385, 4)], [(0x185, 5), (0x285, 8), (0x385, 4)]),  # type 1
    ("maxon-epos4.eds", [(0x185, 2)], []),  # TPDO1 event-driven (255): sent when it changes
    ("elmo-gold.dcf", [(0x185, 7), (0x385, 8)], [(0x185, 7), (0x385, 8)]),  # type 1; TPDO2/4 valid but empty
    ("nanotec-c5e.eds", [(0x185, 3), (0x285, 4), (0x385, 2), (0x485, 4)], []),
    ("technosoft-ipos.eds", [(0x185, 2), (0x285, 3)], []),
])
def test_default_pdos_are_the_files(name: str, first: list, second: list) -> None:
    with Bench(config(name), canopen_master=False) as b:
        b.start()
        b.master.nmt(cia301.NMT_START)
        assert pdo_frames(b.master.cycle(None)) == first
        assert pdo_frames(b.master.cycle(None)) == second


@pytest.mark.parametrize("name", ALL)
def test_sdo_reads_identity_modes_torque_scale_and_link(name: str) -> None:
    cfg = config(name, rated_torque_mNm=2500)
    d = cfg.drive
    with Bench(cfg) as b:
        b.start()
        link = b.drive.link_key
        with b.serving():
            assert read(b.node, 0x1018, 1) == d.vendor_id and read(b.node, 0x1018, 2) == d.product_code
            assert read(b.node, 0x1000) & 0xFFFF == 402
            modes = read(b.node, 0x6502)
            scale = read(b.node, d.rated_current.index, d.rated_current.sub) if d.torque_scale == "rated_current" \
                else (read(b.node, 0x6076) if b.drive.objs.has(0x6076) else None)
            counts = read(b.node, *link)
            assert read(b.node, 0x6041) & 0x4F == 0x40  # switch on disabled, whatever the file's default
    # EPOS4's file gives none: the drive plays CST and the mode its file's 0x6060 powers on in (1, profile position)
    assert modes == {OWN: 0x200, "maxon-epos4.eds": 0x201, "elmo-gold.dcf": 0x3ED, "nanotec-c5e.eds": 0x3EF,
                     "technosoft-ipos.eds": 0x001F0065}[name]
    assert scale == {"nanotec-c5e.eds": 25000, "technosoft-ipos.eds": None}.get(name, 2500)  # mA = 2500 mN m / 0.1
    assert counts == math.floor(0.5 * d.link_counts_per_rev / (2 * math.pi)) == b.drive.axis.encoders()[0]


def test_startup_values_go_only_into_objects_the_file_has() -> None:
    cfg = config("maxon-epos4.eds", max_torque_permille=400, torque_slope_permille_s=5000)
    with Bench(cfg) as b:  # no 0x6072, 0x6087, 0x608F, 0x60E6: the drive's own limits are the configuration's
        b.start()
        with b.serving():
            for index in (0x6072, 0x6087, 0x608F, 0x60E6, 0x1006):
                with pytest.raises(SdoAbortedError) as e:
                    b.node.sdo.upload(index, 0)
                assert e.value.code == 0x06020000, hex(index)
            assert read(b.node, 0x1000) == cia402.DEVICE_TYPE_402  # the file gives no value
            assert read(b.node, 0x1018, 3) == 0 and read(b.node, 0x1017) == cfg.drive.heartbeat_ms
        assert b.drive.torque.max_permille == 400 and b.drive.torque.slope_permille_s == 5000
    cfg = config("nanotec-c5e.eds", motor_counts_per_rev=4096, link_counts_per_rev=2**20)
    with Bench(cfg) as b:
        b.start()
        with b.serving():
            assert (read(b.node, 0x608F, 1), read(b.node, 0x608F, 2)) == (4096, 1)
            assert (read(b.node, 0x60E6, 1), read(b.node, 0x60EB, 1)) == (2**20, 1)
            assert read(b.node, 0x6072) == cfg.drive.max_torque_permille
    with Bench(config("technosoft-ipos.eds")) as b:
        b.start()
        with b.serving():
            assert read(b.node, 0x6060) == 0 and read(b.node, 0x6061) == 0  # no default: 0, and its display


@pytest.mark.parametrize("name", (OWN, *CST_DRIVES))
def test_compact_remap_then_sync_answers_that_tpdo_and_follows_torque(name: str) -> None:
    with Bench(config(name)) as b:
        b.start()
        link = b.drive.link_key
        with b.serving():
            compact_layout(b.node, link)
            write(b.node, cia402.OD_MODES, 0, cia402.MODE_CST)
            assert read(b.node, cia402.OD_MODES_DISPLAY) == cia402.MODE_CST
        b.master.step()
        b.master.nmt(cia301.NMT_START)
        tpdo1 = 0x180 + NODE
        for cw in (0, cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION, cia402.CW_ENABLE_OPERATION):
            frames = b.master.cycle(cw, 200)
            assert pdo_frames(frames) == [(tpdo1, 8)]
        (msg,) = [m for m in frames if m.arbitration_id == tpdo1]
        sw, counts, torque = codec.TPDO_COMPACT.unpack(msg.data)
        assert cia402.decode_state(sw) is S.OPERATION_ENABLED and sw & cia402.SW_CST_TARGET_USED
        assert torque == 200 == b.drive.torque.applied_raw
        assert b.drive.applied_torque == pytest.approx(0.2 * b.cfg.drive.rated_torque_mNm / 1000)
        assert counts == b.drive.axis.encoders()[0] != 0
        frames = b.master.cycle(cia402.CW_ENABLE_OPERATION, -150)
        assert codec.TPDO_COMPACT.unpack([m for m in frames if m.arbitration_id == tpdo1][0].data)[2] == -150


def test_the_nanotec_caps_the_torque_at_its_peak_current() -> None:
    """Nanotec's manual: the target torque may not exceed the peak torque, 0x2031 (max motor current [mA]) x kt.
    Preset as commissioned for the config (the least current allowing max_torque_permille of the rated 10000 mA);
    written lower in pre-operational, the drive applies no more than peak / rated of its rated torque."""
    with Bench(config("nanotec-c5e.eds", peak_current="0x2031:0")) as b:
        b.start()
        assert b.drive.torque.peak_permille == 1000
        with b.serving():
            assert read(b.node, 0x2031) == 10000 and read(b.node, 0x203B, 1) == 10000
            compact_layout(b.node, b.drive.link_key)
            write(b.node, 0x2031, 0, 1000)  # the file's own value: 1 A of a kt = 0.1 N m/A motor
            write(b.node, cia402.OD_MODES, 0, cia402.MODE_CST)
        assert b.drive.torque.peak_permille == 100
        b.master.step()
        b.master.nmt(cia301.NMT_START)
        for cw in (0, cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION, cia402.CW_ENABLE_OPERATION):
            frames = b.master.cycle(cw, 500)
        (msg,) = [m for m in frames if m.arbitration_id == 0x180 + NODE]
        assert codec.TPDO_COMPACT.unpack(msg.data)[2] == 100 == b.drive.torque.applied_raw  # 0.1 N m, not 0.5
        assert b.drive.torque.limited
    with Bench(config("nanotec-c5e.eds")) as b:  # without drive.peak_current: no cap (and 0x2031 as the file has it)
        b.start()
        assert b.drive.torque.peak_permille is None
        with b.serving():
            assert read(b.node, 0x2031) == 1000


def test_a_drive_without_cst_refuses_mode_10_and_bring_up_refuses_it() -> None:
    cfg = config("technosoft-ipos.eds")
    with Bench(cfg) as b:
        b.start()
        with b.serving():
            assert not read(b.node, 0x6502) & cia402.SUPPORTED_MODES_CST_BIT
            with pytest.raises(SdoAbortedError) as e:
                write(b.node, cia402.OD_MODES, 0, cia402.MODE_CST)
            assert e.value.code == 0x06090030
            write(b.node, cia402.OD_MODES, 0, 1)  # profile position: its 0x6502 has it
            assert read(b.node, cia402.OD_MODES_DISPLAY) == 1
            session = DriveSession(b.cfg, open_bus(BusConfig("virtual", b.channel), bringup_filters(NODE)))
            try:
                with pytest.raises(BringUpError, match="cyclic synchronous torque not supported"):
                    session.bring_up()
            finally:
                session.close()


@pytest.mark.parametrize(("name", "link", "message"), [
    ("technosoft-ipos.eds", "0x60E4:1", r"drive\.link_position: 0x60E4:1 is not an object of technosoft-ipos\.eds"),
    ("elmo-gold.dcf", "0x60E4:1", r"drive\.link_position: 0x60E4:1 is not an object of elmo-gold\.dcf"),
    ("maxon-epos4.eds", "0x6502:0", r"drive\.link_position: 0x6502:0 is not an INTEGER32 in maxon-epos4\.eds"),
    ("nanotec-c5e.eds", "0x606C:0", r"drive\.link_position: 0x606C:0 is a value the drive computes"),
])
def test_a_link_object_the_file_cannot_carry_is_a_config_error(name: str, link: str, message: str) -> None:
    bus = can.Bus(interface="virtual", channel="eds-link")
    try:
        with pytest.raises(ConfigError, match=message):
            DriveNode(config(name, link_position=link), bus)
    finally:
        bus.shutdown()


def test_eds_option_overrides_the_config() -> None:
    cfg = make_config(drive={"link_position": "0x60E4:1", "vendor_id": 0xFB, "product_code": 0x61500000})
    with Bench(cfg, eds=real_drive("maxon-epos4.eds")) as b:
        assert b.drive.objs.eds_path == real_drive("maxon-epos4.eds") and not b.drive.objs.has(0x6072)


def test_objects_the_file_leaves_without_a_value_read_0() -> None:
    """Nanotec's ``DefaultValue=`` (empty: canopen keeps no default) and EPOS4's missing defaults read 0."""
    with Bench(config("nanotec-c5e.eds")) as b:
        b.start()
        with b.serving():
            assert read(b.node, 0x1018, 4) == 0 and read(b.node, 0x203B, 5) == 0
    with Bench(config("maxon-epos4.eds")) as b:
        b.start()
        with b.serving():
            assert read(b.node, 0x1018, 4) == 0 and read(b.node, 0x1001) == 0


def test_cst_support_follows_0x6502_as_preset() -> None:
    """An override of 0x6502 without bit 9 makes the emulator's own drive one without CST: it refuses mode 10."""
    with Bench(config(OWN), overrides={(0x6502, 0): 0x7F}) as b:
        b.start()
        with b.serving():
            with pytest.raises(SdoAbortedError) as e:
                write(b.node, cia402.OD_MODES, 0, cia402.MODE_CST)
            assert e.value.code == 0x06090030


@pytest.mark.parametrize(("name", "dummy"), [("nanotec-c5e.eds", 0x0006), ("elmo-gold.dcf", 0x0005)])
def test_dummy_entries_where_the_file_allows_them(name: str, dummy: int) -> None:
    """[DummyUsage]: an RPDO may skip bytes with a data type entry (Nanotec: UNSIGNED16, Elmo: UNSIGNED8 only);
    a TPDO may not, nor may a file without it (the emulator's own)."""
    bits = 16 if dummy == 0x0006 else 8
    with Bench(config(name)) as b:
        b.start()
        link = b.drive.link_key
        with b.serving():
            compact_layout(b.node, link)
            remap(b.node, cia301.RPDO_COMM, (mapping(cia402.OD_CONTROLWORD, 0, 16), mapping(dummy, 0, bits),
                                             mapping(cia402.OD_TARGET_TORQUE, 0, 16)))
            write(b.node, cia402.OD_MODES, 0, cia402.MODE_CST)
            write(b.node, cia301.TPDO_COMM, 1, read(b.node, cia301.TPDO_COMM, 1) | cia301.COB_INVALID)
            write(b.node, cia301.TPDO_MAP, 0, 0)
            with pytest.raises(SdoAbortedError) as e:
                write(b.node, cia301.TPDO_MAP, 1, mapping(dummy, 0, bits))
            assert e.value.code == 0x06040041
        b.master.step()
        b.master.nmt(cia301.NMT_START)
        for cw in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
            b.clock.advance(b.drive.period)
            b.master.send(0x200 + NODE, cw.to_bytes(2, "little") + bytes(bits // 8) + (120).to_bytes(2, "little"))
            b.master.send(cia301.SYNC_ID)
            b.master.step()
        assert b.drive.state is S.OPERATION_ENABLED and b.drive.torque.applied_raw == 120
    with Bench(config(OWN)) as b:
        b.start()
        with b.serving():
            write(b.node, cia301.RPDO_COMM, 1, read(b.node, cia301.RPDO_COMM, 1) | cia301.COB_INVALID)
            write(b.node, cia301.RPDO_MAP, 0, 0)
            with pytest.raises(SdoAbortedError) as e:
                write(b.node, cia301.RPDO_MAP, 1, mapping(dummy, 0, bits))
            assert e.value.code == 0x06040041


def test_a_file_whose_0x6060_cannot_hold_10_has_no_cst(tmp_path) -> None:
    """0x6502 bit 9 set but 0x6060 limited to 0..9: the drive does not support CST (refuses 10, accepts 0)."""
    eds = tmp_path / "no-cst.eds"
    eds.write_text(EDS_PATH.read_text().replace("AccessType=rww\nDefaultValue=10\n",
                                                "AccessType=rww\nDefaultValue=0\nLowLimit=0\nHighLimit=9\n", 1))
    with Bench(config(OWN), eds=eds) as b:
        b.start()
        assert cia402.MODE_CST not in b.drive.device.supported_modes
        with b.serving():
            assert read(b.node, 0x6502) & cia402.SUPPORTED_MODES_CST_BIT
            with pytest.raises(SdoAbortedError):
                write(b.node, cia402.OD_MODES, 0, cia402.MODE_CST)
            write(b.node, cia402.OD_MODES, 0, 0)


def _emcys(frames: list[can.Message]) -> list[int]:
    return [int.from_bytes(m.data[:2], "little") for m in frames if m.arbitration_id == cia301.EMCY_BASE + NODE]


@pytest.mark.parametrize("name", (OWN, *CST_DRIVES))
def test_the_interpolation_period_is_the_drives_sync_cycle(name: str) -> None:
    """0x60C2 (every CST file has it, the emulator's own too) powers on as the control period and is honoured: written
    as 2 ms, the SYNC watchdog counts 2 ms periods; written back, the control period again, exactly."""
    cfg = config(name)
    cfg = dataclasses.replace(cfg, emulator=dataclasses.replace(cfg.emulator, sync_timeout_periods=5))
    with Bench(cfg) as b:
        b.start()
        with b.serving():
            assert (read(b.node, 0x60C2, 1), read(b.node, 0x60C2, 2)) == (1, -3)  # 1 kHz
            write(b.node, 0x60C2, 1, 2)
            compact_layout(b.node, b.drive.link_key)  # RPDO1: controlword, target torque
            write(b.node, cia402.OD_MODES, 0, cia402.MODE_CST)
        assert (b.drive.sync.period, b.drive.sync.wall_period) == (pytest.approx(0.002), pytest.approx(0.002))
        b.enable()
        assert b.drive.state is S.OPERATION_ENABLED
        b.clock.advance(0.009)  # 4.5 periods of 2 ms without SYNC: quiet (at 1 ms the watchdog had fired)
        assert _emcys(b.master.step()) == []
        b.clock.advance(0.002)
        assert _emcys(b.master.step()) == [cia301.EMCY_RPDO_TIMEOUT]
        with b.serving():
            write(b.node, 0x60C2, 1, 1)
        assert b.drive.sync.period == cfg.period and b.drive.sync.wall_period == cfg.period
