"""The rules of writing PDO parameters, each refusal with its CiA 301 SDO abort code.

A master configures a PDO by CiA 301's dynamic mapping procedure (what canopen's ``PdoMap.save`` does), in NMT
Pre-operational: (1) COB-ID with bit 31 set (not valid), keeping bit 30 as the drive has it, (2) mapping sub 0 =
0, (3) the entries, (4) sub 0 = their number, (5) COB-ID with bit 31 clear. :func:`check_write` refuses what a
strict drive refuses (the file's LowLimit / HighLimit are checked before, for every object, by
:mod:`emulator.sdo_effects`):

=========================================================================  ==========  ============================
write                                                                      abort       source
=========================================================================  ==========  ============================
any PDO communication or mapping parameter outside NMT Pre-operational     0x08000022  device state (issue 8)
mapping of a valid PDO; an entry while sub 0 is not 0                      0x06010000  CANopenNode ``CO_PDO.c``
                                                                                       ``OD_write_PDO_mapping``:
                                                                                       ``ODR_UNSUPP_ACCESS``
an entry the drive cannot map (missing object, not PDO-mappable, wrong     0x06040041  CiA 301
direction or length), or sub 0 = n over a zero entry
sub 0 above the number of entry sub-indices, or entries over 64 bits       0x06040042  CiA 301, CANopenNode
COB-ID with bit 29 (29-bit id) or any of bits 11..28 set; a new CAN-ID     0x06090030  CANopenNode
for a valid PDO; a restricted CAN-ID or a PDO without mapping made valid;              ``OD_write_14xx/18xx``:
bit 30 clear where the file's default COB-ID sets it (no RTR on this PDO)              ``ODR_INVALID_VALUE``
transmission type 241..253; inhibit time or SYNC start value of a valid    0x06090030  CiA 301, CANopenNode
PDO; SYNC start value above 240
=========================================================================  ==========  ============================

Why 0x06010000 for the mapping of a valid PDO: CiA 301 names no code for it; CANopenNode (the reference open
stack) answers "unsupported access to an object", and canopen's ``LocalNode`` checks nothing, so CANopenNode's
practice is the one to follow. 0x08000022 ("present device state") stays for the NMT state.
"""

from __future__ import annotations

from canopen.sdo import SdoAbortedError

from emulator import pdo
from emulator.od import DriveObjects
from flexrt.protocol import cia301


def check_write(objs: DriveObjects, index: int, subindex: int, value: int, preoperational: bool) -> None:
    """Raise ``SdoAbortedError`` if writing raw ``value`` to PDO parameter (index, subindex) breaks the rules."""
    if not preoperational:
        raise SdoAbortedError(cia301.ABORT_DEVICE_STATE)
    receive = cia301.is_receive_pdo_parameter(index)
    if index >= (cia301.RPDO_MAP if receive else cia301.TPDO_MAP):
        _check_mapping(objs, index, subindex, value)
    else:
        _check_communication(objs, index, subindex, value)


def _valid(objs: DriveObjects, comm_index: int) -> bool:
    return not objs.stored(comm_index, cia301.PDO_COB_ID_SUB) & cia301.COB_INVALID


def _check_communication(objs: DriveObjects, index: int, subindex: int, value: int) -> None:
    if subindex == cia301.PDO_COB_ID_SUB:
        _check_cob_id(objs, index, value)
        return
    transmit = not cia301.is_receive_pdo_parameter(index)
    if ((subindex == cia301.PDO_TRANSMISSION_SUB and not cia301.valid_transmission_type(value))
            or (transmit and subindex == cia301.PDO_INHIBIT_SUB and _valid(objs, index))
            or (transmit and subindex == cia301.PDO_SYNC_START_SUB
                and (_valid(objs, index) or value > cia301.TRANSMISSION_SYNC_MAX))):
        raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)


def _check_cob_id(objs: DriveObjects, index: int, value: int) -> None:
    if value & (cia301.COB_EXTENDED | cia301.COB_ID_RESERVED):
        raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
    if objs.file_value(index, cia301.PDO_COB_ID_SUB) & cia301.COB_NO_RTR and not value & cia301.COB_NO_RTR:
        raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)  # this PDO cannot be requested by RTR
    if value & cia301.COB_INVALID:
        return
    cob = value & cia301.COB_ID_MASK
    old = objs.stored(index, cia301.PDO_COB_ID_SUB)
    if not old & cia301.COB_INVALID and cob != old & cia301.COB_ID_MASK:
        raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)  # new CAN-ID for a valid PDO
    if any(lo <= cob <= hi for lo, hi in cia301.RESTRICTED_COB_IDS):
        raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
    if objs.stored(index + cia301.MAP_OFFSET, 0) == 0:
        raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)  # nothing mapped


def _check_mapping(objs: DriveObjects, index: int, subindex: int, value: int) -> None:
    receive = cia301.is_receive_pdo_parameter(index)
    if _valid(objs, pdo.comm_of(index)):
        raise SdoAbortedError(cia301.ABORT_UNSUPPORTED)  # mapping of a valid PDO
    if subindex == 0:
        if value > pdo.entry_subs(objs, index):
            raise SdoAbortedError(cia301.ABORT_PDO_LENGTH)
        total = 0
        for sub in range(1, value + 1):
            entry = objs.stored(index, sub)
            if entry == 0:
                raise SdoAbortedError(cia301.ABORT_CANNOT_MAP)
            total += pdo.entry(objs, entry, receive)[2]
        if total > cia301.MAX_PDO_BITS:
            raise SdoAbortedError(cia301.ABORT_PDO_LENGTH)
        return
    if objs.stored(index, 0) != 0:
        raise SdoAbortedError(cia301.ABORT_UNSUPPORTED)  # entries change only while sub 0 is 0
    if value != 0:
        pdo.entry(objs, value, receive)
