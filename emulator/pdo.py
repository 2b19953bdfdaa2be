"""PDO configuration: mapping rules checked on SDO writes, and precompiled layouts read from the OD.

Communication parameters 0x1400 (RPDO1) and 0x1800.. (TPDOn): sub 1 COB-ID (bit 31 = PDO not valid,
bit 30 = no RTR, bit 29 = 29-bit id, not supported), sub 2 transmission type. Mapping parameters 0x1600 /
0x1A00..: sub 0 number of entries, subs 1..8 ``index << 16 | subindex << 8 | bits``.

The rules follow CiA 301's dynamic mapping procedure (what ``canopen``'s ``PdoMap.save`` does): disable the PDO,
set sub 0 to 0, write the entries, set sub 0 to their number, enable the PDO.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from canopen import objectdictionary as odt
from canopen.sdo import SdoAbortedError

from emulator.od import DriveObjects, Key
from flexrt.protocol import cia301

RPDO_COMM = (cia301.RPDO_COMM,)  # the emulated drive has RPDO1 and TPDO1-3
RPDO_MAP = (cia301.RPDO_MAP,)
TPDO_COMM = tuple(cia301.TPDO_COMM + n for n in range(3))
TPDO_MAP = tuple(cia301.TPDO_MAP + n for n in range(3))

_FORMATS = {
    odt.INTEGER8: "b", odt.UNSIGNED8: "B", odt.INTEGER16: "h", odt.UNSIGNED16: "H",
    odt.INTEGER32: "i", odt.UNSIGNED32: "I",
}


def is_rpdo_comm(index: int) -> bool:
    return index in RPDO_COMM


def is_pdo_object(index: int) -> bool:
    return index in RPDO_COMM or index in RPDO_MAP or index in TPDO_COMM or index in TPDO_MAP


def _comm_of(index: int) -> int:
    return index - cia301.MAP_OFFSET  # 0x1600 -> 0x1400, 0x1A00 -> 0x1800


def _entry(objs: DriveObjects, value: int, receive: bool) -> tuple[Key, str, int]:
    """(key, struct format char, bits) of a mapping entry; raises SdoAbortedError if it cannot be mapped."""
    index, subindex, bits = cia301.unmapping(value)
    try:
        var = objs.variable(index, subindex)
    except SdoAbortedError:
        raise SdoAbortedError(cia301.ABORT_CANNOT_MAP) from None
    fmt = _FORMATS.get(var.data_type)
    allowed = var.writable if receive else var.readable
    if not var.pdo_mappable or fmt is None or not allowed or bits != len(var):
        raise SdoAbortedError(cia301.ABORT_CANNOT_MAP)
    return (index, subindex), fmt, bits


def check_write(objs: DriveObjects, index: int, subindex: int, value: int) -> None:
    """Raise ``SdoAbortedError`` if writing ``value`` to a PDO parameter breaks the CiA 301 rules."""
    if index in RPDO_COMM or index in TPDO_COMM:
        if subindex == 1:
            if value & cia301.COB_EXTENDED:
                raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
            old = objs.stored(index, 1)
            cob, valid = value & cia301.COB_ID_MASK, not value & cia301.COB_INVALID
            if valid and not old & cia301.COB_INVALID and cob != old & cia301.COB_ID_MASK:
                raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)  # COB-ID change of a valid PDO
            if valid and any(lo <= cob <= hi for lo, hi in cia301.RESTRICTED_COB_IDS):
                raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
        elif subindex == 2 and not cia301.valid_transmission_type(value):
            raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
        return
    if index in RPDO_MAP or index in TPDO_MAP:
        receive = cia301.is_receive_pdo_parameter(index)
        if not objs.stored(_comm_of(index), 1) & cia301.COB_INVALID:
            raise SdoAbortedError(cia301.ABORT_DEVICE_STATE)  # mapping of a valid PDO
        if subindex == 0:
            if value > cia301.MAX_MAP_ENTRIES:
                raise SdoAbortedError(cia301.ABORT_VALUE_HIGH)
            total = 0
            for sub in range(1, value + 1):
                entry = objs.stored(index, sub)
                if entry == 0:
                    raise SdoAbortedError(cia301.ABORT_CANNOT_MAP)
                total += _entry(objs, entry, receive)[2]
            if total > cia301.MAX_PDO_BITS:
                raise SdoAbortedError(cia301.ABORT_PDO_LENGTH)
        else:
            if objs.stored(index, 0) != 0:
                raise SdoAbortedError(cia301.ABORT_DEVICE_STATE)  # entries change only while sub 0 is 0
            if value != 0:
                _entry(objs, value, receive)


@dataclass(frozen=True)
class PdoLayout:
    """One PDO as configured: COB-ID, validity, transmission type, mapped objects and their packed layout."""

    number: int  # 1-based PDO number
    cob_id: int
    enabled: bool
    transmission_type: int
    keys: tuple[Key, ...]
    codec: struct.Struct

    @property
    def size(self) -> int:
        """Payload length [bytes] (the expected DLC)."""
        return self.codec.size

    @property
    def synchronous(self) -> bool:
        """Transmission types 0..240 act on SYNC; 254/255 are event-driven."""
        return self.transmission_type <= cia301.TRANSMISSION_SYNC_MAX


def read_layout(objs: DriveObjects, comm_index: int, map_index: int, number: int) -> PdoLayout:
    """The layout configured in the OD now; an inconsistent configuration gives a disabled PDO."""
    receive = cia301.is_receive_pdo_parameter(comm_index)
    cob = objs.stored(comm_index, 1)
    trans = objs.stored(comm_index, 2)
    keys: list[Key] = []
    fmt = "<"
    enabled = not cob & cia301.COB_INVALID and not cob & cia301.COB_EXTENDED and cia301.valid_transmission_type(trans)
    try:
        for sub in range(1, min(objs.stored(map_index, 0), cia301.MAX_MAP_ENTRIES) + 1):
            key, char, _ = _entry(objs, objs.stored(map_index, sub), receive)
            keys.append(key)
            fmt += char
    except SdoAbortedError:
        enabled, keys, fmt = False, [], "<"
    codec = struct.Struct(fmt)
    if codec.size * 8 > cia301.MAX_PDO_BITS:
        enabled, keys, codec = False, [], struct.Struct("<")
    return PdoLayout(number, cob & cia301.COB_ID_MASK, enabled, trans, tuple(keys), codec)


def read_rpdos(objs: DriveObjects) -> list[PdoLayout]:
    return [read_layout(objs, c, m, i + 1) for i, (c, m) in enumerate(zip(RPDO_COMM, RPDO_MAP, strict=True))]


def read_tpdos(objs: DriveObjects) -> list[PdoLayout]:
    return [read_layout(objs, c, m, i + 1) for i, (c, m) in enumerate(zip(TPDO_COMM, TPDO_MAP, strict=True))]
