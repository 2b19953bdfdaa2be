"""Frame layouts: every payload the cycle packs or unpacks, as a precompiled little-endian :class:`struct.Struct`.

With :class:`flexrt.model.scaling.Scaling` (raw integers <-> SI) this is the only place where counts, per-mille
and bits exist. COB-IDs and the other CiA 301 facts are in :mod:`flexrt.protocol.cia301`.
"""

from __future__ import annotations

import struct

# --- process data layouts (little-endian) --------------------------------------------------------
TPDO1 = struct.Struct("<Hhb")  # statusword 0x6041, torque actual 0x6077 (per-mille), mode display 0x6061
TPDO2 = struct.Struct("<ii")  # motor position 0x6064 [counts], motor velocity 0x606C [counts/s]
TPDO3 = struct.Struct("<i")  # link position 0x60E4:01 [counts]
TPDO_COMPACT = struct.Struct("<Hih")  # compact TPDO1: statusword, link position [counts], torque actual (pdomap)
TPDO_STAMP = struct.Struct("<I")  # high-resolution time stamp 0x1013 [us] (pdomap compact_stamped: TPDO2)
TPDO_MOTOR = struct.Struct("<i")  # motor position 0x6064 [counts] (pdomap compact_dual: TPDO2)
RPDO1 = struct.Struct("<Hh")  # controlword 0x6040, target torque 0x6071 (per-mille)
EMCY = struct.Struct("<HB5s")  # error code, error register 0x1001, vendor bytes
NMT = struct.Struct("<BB")  # command, node id (0 = all)
HEARTBEAT = struct.Struct("<B")
SDO_REQUEST = struct.Struct("<BHB4x")  # command specifier, index, sub-index, 4 bytes of data (expedited) / reserved

INT16_MIN, INT16_MAX = -32768, 32767
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def clamp_i32(v: int) -> int:
    return INT32_MIN if v < INT32_MIN else (INT32_MAX if v > INT32_MAX else v)
