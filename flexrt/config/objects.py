"""The drive's dictionary objects as the config names them (``drive.link_position``, ``drive.sdo``): their own
section types, beside :mod:`flexrt.config.sections`, which re-exports them."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ObjectRef:
    """An object of the drive's dictionary: ``index`` and ``sub``; YAML ``"0x60E4:1"``, ``"0x6064"`` (sub 0) or
    ``[0x60E4, 1]``."""

    index: int  #: the object's index, 0x1000..0xFFFF
    sub: int = 0  #: its sub-index, 0..255

    def __str__(self) -> str:
        return f"0x{self.index:04X}:{self.sub}"


@dataclass(frozen=True)
class SdoWrite:
    """One extra SDO download at bring-up (ros2_canopen's ``sdo:``): ``value`` (raw integer) into ``object``, typed
    as the drive's EDS says (without an EDS: ``size`` bytes, ``signed`` or not)."""

    object: ObjectRef  #: the object written, e.g. ``"0x6076:0"``
    value: int  #: the raw integer written
    size: int | None = None  #: [bytes] 1, 2 or 4; null: from the EDS
    signed: bool = False  #: without an EDS: the value is a signed integer
