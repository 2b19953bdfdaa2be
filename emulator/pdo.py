"""PDO configuration: the PDOs the drive's file has, mapping entries, and the precompiled layouts read from the OD.

The drive has the PDOs its file has: RPDOn where both 0x1400 + n - 1 (communication) and 0x1600 + n - 1
(mapping) exist, TPDOn likewise at 0x1800 / 0x1A00. Communication parameter: sub 1 COB-ID (bit 31 = PDO not
valid, bit 30 = no RTR, bit 29 = 29-bit id, not supported), sub 2 transmission type; mapping parameter: sub 0
number of entries, subs 1.. ``index << 16 | subindex << 8 | bits``. The rules of writing them are in
:mod:`emulator.pdo_rules`.

An entry can be mapped when its object exists, is PDO-mappable, has the direction (a TPDO maps what the drive
sends: access ro, const, rw or rwr; an RPDO what it receives: wo, rw or rww; CiA 306's access types), is a
whole number of bytes of a numeric type, and the entry's length is the object's. An RPDO may also map a dummy
(data type entry 0x0002..0x0007, sub 0, of its length) where the file's ``[DummyUsage]`` enables it: those
bytes are skipped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from canopen import objectdictionary as odt
from canopen.sdo import SdoAbortedError

from emulator.od import DriveObjects, Key
from flexrt.protocol import cia301

_FORMATS = {
    odt.INTEGER8: "b", odt.UNSIGNED8: "B", odt.INTEGER16: "h", odt.UNSIGNED16: "H",
    odt.INTEGER32: "i", odt.UNSIGNED32: "I", odt.INTEGER64: "q", odt.UNSIGNED64: "Q",
    odt.REAL32: "f", odt.REAL64: "d",
}
_SENDS = frozenset({"ro", "const", "rw", "rwr"})  # access types a TPDO may map
_RECEIVES = frozenset({"wo", "rw", "rww"})  # access types an RPDO may map


def comm_of(index: int) -> int:
    """The communication parameter of a mapping parameter (0x1600 -> 0x1400, 0x1A00 -> 0x1800)."""
    return index - cia301.MAP_OFFSET


def pdo_indices(objs: DriveObjects, receive: bool) -> tuple[tuple[int, int], ...]:
    """(communication, mapping) index of each RPDO (``receive``) or TPDO of the file, in PDO number order (PDO n
    at 0x1400 / 0x1800 + n - 1)."""
    base = cia301.RPDO_COMM if receive else cia301.TPDO_COMM
    indices = sorted(i for i in objs.object_dictionary.indices if base <= i < base + cia301.MAX_PDOS)
    return tuple((c, c + cia301.MAP_OFFSET) for c in indices
                 if objs.has(c, cia301.PDO_COB_ID_SUB) and objs.has(c + cia301.MAP_OFFSET, 0))


def entry_subs(objs: DriveObjects, map_index: int) -> int:
    """How many mapping entries the mapping parameter has (its highest sub-index)."""
    obj = objs.object_dictionary[map_index]
    return 0 if isinstance(obj, odt.ODVariable) else max(obj.subindices)


def entry(objs: DriveObjects, value: int, receive: bool) -> tuple[Key | None, str, int]:
    """(key, struct format, bits) of a mapping entry (key None and a pad format for a dummy); ``SdoAbortedError``
    0x06040041 if it cannot be mapped."""
    index, subindex, bits = cia301.unmapping(value)
    try:
        var = objs.variable(index, subindex)
    except SdoAbortedError:
        raise SdoAbortedError(cia301.ABORT_CANNOT_MAP) from None
    if index in cia301.DUMMY_INDICES:  # canopen's import has it only where [DummyUsage] enables it
        if not receive or subindex != 0 or bits != len(var) or bits % 8:
            raise SdoAbortedError(cia301.ABORT_CANNOT_MAP)
        return None, f"{bits // 8}x", bits
    fmt = _FORMATS.get(var.data_type)
    allowed = var.access_type in (_RECEIVES if receive else _SENDS)
    if not var.pdo_mappable or fmt is None or not allowed or bits != len(var):
        raise SdoAbortedError(cia301.ABORT_CANNOT_MAP)
    return (index, subindex), fmt, bits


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
    """The layout configured in the OD now; an inconsistent or empty mapping gives a disabled PDO (as a CANopen
    stack does at initialisation). A file without sub 2 gives transmission type 255."""
    receive = cia301.is_receive_pdo_parameter(comm_index)
    cob = objs.stored(comm_index, cia301.PDO_COB_ID_SUB)
    trans = objs.param(comm_index, cia301.PDO_TRANSMISSION_SUB)
    trans = cia301.TRANSMISSION_EVENT[-1] if trans is None else trans
    keys: list[Key] = []
    fmt = "<"
    try:
        for sub in range(1, min(objs.stored(map_index, 0), entry_subs(objs, map_index)) + 1):
            key, char, _ = entry(objs, objs.stored(map_index, sub), receive)
            if key is not None:
                keys.append(key)
            fmt += char
    except SdoAbortedError:
        keys, fmt = [], "<"
    codec = struct.Struct(fmt)
    enabled = (not cob & (cia301.COB_INVALID | cia301.COB_EXTENDED) and cia301.valid_transmission_type(trans)
               and 0 < codec.size * 8 <= cia301.MAX_PDO_BITS)
    return PdoLayout(number, cob & cia301.COB_ID_MASK, enabled, trans, tuple(keys), codec)


def read_pdos(objs: DriveObjects, receive: bool) -> list[PdoLayout]:
    """The RPDOs (``receive``) or TPDOs of the file as configured now, in number order."""
    base = cia301.RPDO_COMM if receive else cia301.TPDO_COMM
    return [read_layout(objs, c, m, c - base + 1) for c, m in pdo_indices(objs, receive)]
