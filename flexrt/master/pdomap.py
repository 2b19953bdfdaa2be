"""The cyclic process-data layouts the master maps at bring-up, and how the loop reads them.

Four layouts (``drive.pdo_layout``):

``standard``
    TPDO1 statusword, torque actual, mode display (5 bytes); TPDO2 motor position and velocity (8); TPDO3 link
    position (4), on the CiA 301 predefined COB-IDs. A sample is the three frames, in that order, after each SYNC.
``compact``
    One 8-byte TPDO1: statusword u16, link position i32, torque actual i16; TPDO2 and TPDO3 disabled. Everything the
    control step needs in one frame: a cycle is SYNC + TPDO1 + RPDO1, two frames fewer on the bus and through every
    hop of a software bus (bus time and load: docs/design.md, "PDO layout"). The motor-side encoder is not sampled
    (its record columns stay NaN).
``compact_stamped``
    ``compact``'s TPDO1, then a 4-byte TPDO2: the drive's high-resolution time stamp 0x1013 [us] of its SYNC
    latch (CiA 301), so the master knows when each sample was taken (``sensing.timestamps: drive``,
    :mod:`flexrt.master.cycle.stamps`). One frame more per cycle (~0.1 ms of a 1 Mbit/s bus).

``compact_dual``
    ``compact``'s TPDO1, then a 4-byte TPDO2: the motor encoder, position actual 0x6064 [counts], latched on the same
    SYNC. Both encoders for the two-encoder observer (``observer.measure: [link, motor]``) in 4 frames a cycle (the
    standard layout's 5 carry them too, with the motor velocity and mode display the step does not use).

RPDO1 (controlword, target torque) is the same in all. The mapping entries are CiA 301's
``index << 16 | subindex << 8 | bits``; each TPDO's fields name slots of the sample (:data:`SAMPLE_FIELDS`,
:mod:`flexrt.master.cycle.sample`).

The link encoder is the object ``drive.link_position`` names (``link``: 0x60E4:1 by default, Elmo's 0x20A0:0, ...),
INTEGER32 by contract in both layouts, so the payload layouts (:mod:`flexrt.protocol.codec`) do not depend on it:
only the mapping entries bring-up writes do. The cycle uses a layout's COB-IDs, payload layouts and fields.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Protocol

from flexrt.config.sections import MOTOR_LAYOUTS, PDO_LAYOUTS
from flexrt.errors import ConfigError
from flexrt.protocol import cia301, codec
from flexrt.protocol import cia402 as c

# slots of one sample (raw integers), in the sample assembler's preallocated list
SW, TQ, MODE, Q1, DQ1, Q2, STAMP = range(7)
SAMPLE_FIELDS = ("statusword", "torque_actual", "mode_display", "motor_position", "motor_velocity", "link_position",
                 "time_stamp")


@dataclass(frozen=True)
class Pdo:
    """One PDO of a layout: name, communication and mapping indices, COB-ID; ``entries`` None = disabled.

    TPDOs also carry their payload ``layout`` and the sample slots its values go to, in payload order.
    """

    name: str
    comm: int
    map: int
    cob_id: int
    entries: tuple[int, ...] | None
    layout: struct.Struct | None = None
    fields: tuple[int, ...] = ()

    @property
    def enabled(self) -> bool:
        return self.entries is not None


class ObjectLike(Protocol):
    """An object of the drive's dictionary (:class:`flexrt.config.ObjectRef`)."""

    index: int
    sub: int


STATUSWORD = cia301.mapping(c.OD_STATUSWORD, 0, 16)
TORQUE_ACTUAL = cia301.mapping(c.OD_TORQUE_ACTUAL, 0, 16)
MODES_DISPLAY = cia301.mapping(c.OD_MODES_DISPLAY, 0, 8)
POSITION = cia301.mapping(c.OD_POSITION_ACTUAL, 0, 32)
VELOCITY = cia301.mapping(c.OD_VELOCITY_ACTUAL, 0, 32)
LINK_BITS = 32  # the link encoder's object is an INTEGER32, whatever object carries it
LINK_POSITION = cia301.mapping(c.OD_ADDITIONAL_POSITION, 1, LINK_BITS)  # the default link object, 0x60E4:1
CONTROLWORD = cia301.mapping(c.OD_CONTROLWORD, 0, 16)
TARGET_TORQUE = cia301.mapping(c.OD_TARGET_TORQUE, 0, 16)
TIME_STAMP = cia301.mapping(cia301.OD_TIME_STAMP, 0, 32)


def rpdo(node_id: int) -> Pdo:
    """RPDO1: controlword, target torque (both layouts)."""
    return Pdo("RPDO1", cia301.RPDO_COMM, cia301.RPDO_MAP, cia301.RPDO1_BASE + node_id, (CONTROLWORD, TARGET_TORQUE))


def link_entry(link: ObjectLike | None) -> int:
    """The mapping entry of the link encoder ``link`` (None: 0x60E4:1)."""
    return LINK_POSITION if link is None else cia301.mapping(link.index, link.sub, LINK_BITS)


def tpdos(node_id: int, layout: str = "standard", link: ObjectLike | None = None) -> tuple[Pdo, ...]:
    """TPDO1-3 of ``layout``, in the order the drive sends them; disabled ones have ``entries`` None. ``link``:
    the object carrying the link encoder (``drive.link_position``; None: 0x60E4:1)."""
    link_position = link_entry(link)
    ids = tuple(base + node_id for base in cia301.TPDO_BASES)
    comm = tuple(cia301.TPDO_COMM + n for n in range(3))
    maps = tuple(cia301.TPDO_MAP + n for n in range(3))
    if layout == "standard":
        return (
            Pdo("TPDO1", comm[0], maps[0], ids[0], (STATUSWORD, TORQUE_ACTUAL, MODES_DISPLAY), codec.TPDO1,
                (SW, TQ, MODE)),
            Pdo("TPDO2", comm[1], maps[1], ids[1], (POSITION, VELOCITY), codec.TPDO2, (Q1, DQ1)),
            Pdo("TPDO3", comm[2], maps[2], ids[2], (link_position,), codec.TPDO3, (Q2,)),
        )
    if layout in ("compact", "compact_stamped", "compact_dual"):
        tpdo1 = Pdo("TPDO1", comm[0], maps[0], ids[0], (STATUSWORD, link_position, TORQUE_ACTUAL), codec.TPDO_COMPACT,
                    (SW, Q2, TQ))
        if layout == "compact_stamped":
            tpdo2 = Pdo("TPDO2", comm[1], maps[1], ids[1], (TIME_STAMP,), codec.TPDO_STAMP, (STAMP,))
        elif layout == "compact_dual":
            tpdo2 = Pdo("TPDO2", comm[1], maps[1], ids[1], (POSITION,), codec.TPDO_MOTOR, (Q1,))
        else:
            tpdo2 = Pdo("TPDO2", comm[1], maps[1], ids[1], None)
        return (tpdo1, tpdo2, Pdo("TPDO3", comm[2], maps[2], ids[2], None))
    raise ValueError(f"unknown PDO layout {layout!r} (one of {', '.join(PDO_LAYOUTS)})")


def sample_pdos(node_id: int, layout: str = "standard", link: ObjectLike | None = None) -> tuple[Pdo, ...]:
    """The TPDOs that make up one sample, in order."""
    return tuple(p for p in tpdos(node_id, layout, link) if p.enabled)


def uses_motor(step: object, layout: str) -> bool:
    """Whether ``step`` measures the motor encoder too (``ControlLaw.uses_motor``: ``observer.measure: [link,
    motor]``); such a step on a layout that does not sample 0x6064 is refused (ConfigError, one line)."""
    wants = bool(getattr(step, "uses_motor", False))
    if wants and layout not in MOTOR_LAYOUTS:
        raise ConfigError(f"drive.pdo_layout: {layout} does not sample the motor encoder 0x6064, which the two-encoder "
                          f"observer needs (use {' or '.join(MOTOR_LAYOUTS)})")
    return wants
