"""Frame layouts and unit scaling: the only place where integers (counts, per-mille, bits) exist.

Each process-data layout is a precompiled :class:`struct.Struct`; :class:`Scaling` converts between SI values
and the raw integers with the drive's own parameters (encoder counts/rev, rated torque 0x6076, max torque 0x6072).
COB-IDs follow CiA 301's predefined connection set for node id ``N``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from flexrt.ops import SCALAR, Ops

# --- COB-ID bases (add the node id) -------------------------------------------------------------
NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
TPDO2_BASE = 0x280
TPDO3_BASE = 0x380
SDO_TX_BASE = 0x580  # drive -> master
SDO_RX_BASE = 0x600  # master -> drive
HEARTBEAT_BASE = 0x700

# --- NMT commands and heartbeat states ----------------------------------------------------------
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMM = 0x82
HB_BOOTUP = 0x00
HB_STOPPED = 0x04
HB_OPERATIONAL = 0x05
HB_PRE_OPERATIONAL = 0x7F

# --- process data layouts (little-endian) --------------------------------------------------------
TPDO1 = struct.Struct("<Hhb")  # statusword 0x6041, torque actual 0x6077 (per-mille), mode display 0x6061
TPDO2 = struct.Struct("<ii")  # motor position 0x6064 [counts], motor velocity 0x606C [counts/s]
TPDO3 = struct.Struct("<i")  # link position 0x60E4:01 [counts]
TPDO_COMPACT = struct.Struct("<Hih")  # compact TPDO1: statusword, link position [counts], torque actual (pdomap)
RPDO1 = struct.Struct("<Hh")  # controlword 0x6040, target torque 0x6071 (per-mille)
EMCY = struct.Struct("<HB5s")  # error code, error register 0x1001, vendor bytes
NMT = struct.Struct("<BB")  # command, node id (0 = all)
HEARTBEAT = struct.Struct("<B")

INT16_MIN, INT16_MAX = -32768, 32767
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Scaling:
    """Drive unit conversions.

    counts_per_rev_link / counts_per_rev_motor: encoder resolution [counts/rev].
    rated_torque_mNm: 0x6076 [mN m]; one torque LSB is rated/1000.
    max_torque_permille: 0x6072, the clamp on the target torque [per-mille of rated].
    """

    counts_per_rev_link: int = 2**17
    counts_per_rev_motor: int = 2**17
    rated_torque_mNm: int = 1000
    max_torque_permille: int = 1000

    @property
    def rated_torque(self) -> float:
        """Rated torque [N m]."""
        return self.rated_torque_mNm / 1000.0

    @property
    def max_torque(self) -> float:
        """Largest torque the drive applies [N m]."""
        return self.max_torque_permille * self.rated_torque / 1000.0

    # Encoders: floor quantisation, as an incremental count does.
    def link_counts(self, q: Any, ops: Ops = SCALAR) -> Any:
        return ops.floor(q * (self.counts_per_rev_link / TWO_PI))

    def link_rad(self, counts: Any) -> Any:
        return counts * (TWO_PI / self.counts_per_rev_link)

    def motor_counts(self, q: Any, ops: Ops = SCALAR) -> Any:
        return ops.floor(q * (self.counts_per_rev_motor / TWO_PI))

    def motor_rad(self, counts: Any) -> Any:
        return counts * (TWO_PI / self.counts_per_rev_motor)

    def quantise_link(self, q: Any, ops: Ops = SCALAR) -> Any:
        """What the controller sees of a true link angle q [rad]."""
        return self.link_rad(self.link_counts(q, ops))

    # Torque: int16 per-mille of rated, clamped to 0x6072.
    def torque_raw(self, tau: Any, ops: Ops = SCALAR) -> Any:
        lim = self.max_torque_permille
        return ops.clip(ops.rint(tau * (1000.0 / self.rated_torque)), -lim, lim)

    def torque_si(self, raw: Any) -> Any:
        return raw * (self.rated_torque / 1000.0)

    def quantise_torque(self, tau: Any, ops: Ops = SCALAR) -> Any:
        """The torque a drive applies for a commanded tau [N m]."""
        return self.torque_si(self.torque_raw(tau, ops))


def clamp_i32(v: int) -> int:
    return INT32_MIN if v < INT32_MIN else (INT32_MAX if v > INT32_MAX else v)
