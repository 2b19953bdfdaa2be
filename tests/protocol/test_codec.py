"""The frame layouts agree with the object dictionary: each struct field has the size and signedness of the
object it carries, in every PDO layout the master maps."""

from __future__ import annotations

import struct

import canopen
import pytest
from canopen import objectdictionary as odt

from emulator.od import EDS_PATH
from flexrt.config.sections import PDO_LAYOUTS
from flexrt.master import pdomap
from flexrt.protocol import cia301, cia402, codec

FORMAT_OF = {odt.INTEGER8: "b", odt.UNSIGNED8: "B", odt.INTEGER16: "h", odt.UNSIGNED16: "H",
             odt.INTEGER32: "i", odt.UNSIGNED32: "I"}


@pytest.fixture(scope="module")
def od() -> odt.ObjectDictionary:
    return canopen.objectdictionary.import_od(str(EDS_PATH))


def _formats(layout: struct.Struct) -> str:
    fmt = layout.format if isinstance(layout.format, str) else layout.format.decode()
    assert fmt[0] == "<", "CANopen process data are little-endian"
    return fmt[1:]


def _variable(od: odt.ObjectDictionary, index: int, sub: int) -> odt.ODVariable:
    obj = od[index]
    return obj if isinstance(obj, odt.ODVariable) else obj[sub]


@pytest.mark.parametrize("layout", PDO_LAYOUTS)
def test_tpdo_layouts_match_the_mapped_objects(od: odt.ObjectDictionary, layout: str) -> None:
    for pdo in pdomap.sample_pdos(1, layout):
        chars = _formats(pdo.layout)
        assert len(chars) == len(pdo.entries), pdo.name
        for char, entry in zip(chars, pdo.entries, strict=True):
            index, sub, bits = cia301.unmapping(entry)
            var = _variable(od, index, sub)
            assert FORMAT_OF[var.data_type] == char, f"{pdo.name}: 0x{index:04X}:{sub} is not {char!r}"
            assert struct.calcsize("<" + char) * 8 == bits == len(var)
        assert pdo.layout.size * 8 == sum(cia301.unmapping(e)[2] for e in pdo.entries) <= cia301.MAX_PDO_BITS


def test_rpdo1_matches_its_mapped_objects(od: odt.ObjectDictionary) -> None:
    rpdo = pdomap.rpdo(1)
    chars = _formats(codec.RPDO1)
    for char, entry in zip(chars, rpdo.entries, strict=True):
        index, sub, _ = cia301.unmapping(entry)
        assert FORMAT_OF[_variable(od, index, sub).data_type] == char


def test_negative_torque_and_position_survive_the_compact_frame() -> None:
    frame = codec.TPDO_COMPACT.pack(0x1237, -123456, -250)
    assert codec.TPDO_COMPACT.unpack(frame) == (0x1237, -123456, -250)
    assert codec.RPDO1.unpack(codec.RPDO1.pack(cia402.CW_ENABLE_OPERATION, -1000)) == (0x0F, -1000)


def test_mapping_entries_round_trip() -> None:
    entry = cia301.mapping(cia402.OD_ADDITIONAL_POSITION, 1, 32)
    assert entry == 0x60E40120
    assert cia301.unmapping(entry) == (0x60E4, 1, 32)


def test_error_register_bits_by_code_class() -> None:
    assert cia301.error_register_bits(cia301.EMCY_OVERCURRENT) == cia301.ERR_GENERIC | cia301.ERR_CURRENT
    assert cia301.error_register_bits(cia301.EMCY_RPDO_TIMEOUT) == cia301.ERR_GENERIC | cia301.ERR_COMMUNICATION
    assert cia301.error_register_bits(cia301.EMCY_CONTROL) == cia301.ERR_GENERIC | cia301.ERR_PROFILE
    assert cia301.error_register_bits(cia301.EMCY_ENCODER) == cia301.ERR_GENERIC | cia301.ERR_PROFILE


def test_every_state_decodes_from_its_own_status_bits() -> None:
    for state, bits in cia402.STATUS_BITS.items():
        for extra in (0, cia402.SW_REMOTE | cia402.SW_WARNING | cia402.SW_CST_TARGET_USED):
            assert cia402.decode_state(bits | extra) is state
        assert cia402.operation_enabled(bits) == (state is cia402.DriveState.OPERATION_ENABLED)
