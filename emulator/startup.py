"""What the run configuration puts into the drive's object dictionary, and what the file says the drive can do.

The ``drive`` section describes the drive the master expects; the emulator makes the played file's drive that
drive, but only through objects the file has (a drive without 0x6072 has none to preset):

- identity 0x1018:01/02 (``vendor_id``, ``product_code``), producer heartbeat 0x1017 (``heartbeat_ms``), max
  torque 0x6072 (``max_torque_permille``), torque slope 0x6087 (``torque_slope_permille_s``);
- the encoder resolutions in the objects the configuration names: ``motor_resolution`` (0x608F:01 increments,
  with 0x608F:02 = 1 revolution) = ``motor_counts_per_rev``, ``link_resolution`` (0x60E6:0n increments, with
  0x60EB:0n = 1 revolution) = ``link_counts_per_rev``;
- the interpolation time period 0x60C2 (value x 10^index s) = the control period: the drive's SYNC cycle, which it
  follows when a master writes another (:func:`interpolation_period`; :meth:`emulator.syncclock.SyncClock.follow`);
- the torque scale: ``torque_scale: rated_torque`` puts ``rated_torque_mNm`` into 0x6076 [mN m];
  ``rated_current`` puts round(``rated_torque_mNm`` / ``torque_constant``) [mA] into the object ``rated_current``
  names (0x6071 / 0x6077 are then per-mille of that current, and rated current x kt is the rated torque), and
  ``peak_current`` (where configured) the least current that allows ``max_torque_permille`` of it: the drive as
  commissioned for the config (``overrides`` play one that is not; the file's own value is Nanotec's 1000 mA).

The link encoder's counts go into ``drive.link_position``, which the file must have as an INTEGER32 that no
other process value uses (:func:`link_object`; ``ConfigError`` naming the key and the object otherwise), or 0x6064:00
itself: a drive whose only encoder is on the output side (an integrated actuator behind its gearbox, a dual-loop
drive reporting the load), its position actual value the link's and no motor encoder to map (the config refuses
the layouts that map one).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from canopen import objectdictionary as odt

from emulator.od import COMPUTED, EDS_PATH, K_POSITION, DriveObjects, Key
from flexrt.config import DriveConfig, ObjectRef
from flexrt.errors import ConfigError
from flexrt.protocol import cia301, cia402

_REVOLUTIONS = {cia402.OD_POSITION_ENCODER_RES: lambda sub: (cia402.OD_POSITION_ENCODER_RES, 2),
                cia402.OD_ADDITIONAL_ENCODER_INC: lambda sub: (cia402.OD_ADDITIONAL_ENCODER_REV, sub)}


def dictionary(drive: DriveConfig, node_id: int, eds: str | Path | None = None,
               overrides: Mapping[Key, int] | None = None, period: float | None = None) -> tuple[DriveObjects, Key]:
    """The object dictionary of ``eds`` (default ``drive.eds``, else the emulator's own) for ``node_id`` with the
    start-up values of ``drive`` (and 0x60C2 = ``period`` [s], the control period) and then ``overrides`` in it, and
    the link encoder's object."""
    objs = DriveObjects(node_id, eds or drive.eds or EDS_PATH)
    if objs.own:
        configured_objects(drive, objs)
    link = link_object(drive, objs)
    objs.set_startup({**startup_values(drive, objs, period), **(overrides or {})}, COMPUTED | {link})
    return objs, link


def configured_objects(drive: DriveConfig, objs: DriveObjects) -> None:
    """The emulator's own dictionary, played for a config written for another drive (a shipped profile without the
    vendor's file): the vendor objects the config names and the dictionary lacks are added - the link encoder
    (INTEGER32, mappable), a rated current and a peak current [mA] (UNSIGNED32) - so that the emulated drive is
    the drive the config describes, as with its file."""
    wanted = [(drive.link_position, "Link position (configured)", odt.INTEGER32, "ro", True)]
    if drive.torque_scale == "rated_current":
        wanted.append((drive.rated_current, "Rated current (configured)", odt.UNSIGNED32, "rw", False))
        if drive.peak_current is not None:
            wanted.append((drive.peak_current, "Peak current (configured)", odt.UNSIGNED32, "rw", False))
    for ref, name, data_type, access, mappable in wanted:
        if not objs.has(ref.index, ref.sub):
            objs.add_variable(name, ref.index, ref.sub, data_type, access, mappable)


def link_object(drive: DriveConfig, objs: DriveObjects) -> Key:
    """The (index, subindex) carrying the link encoder counts; ``ConfigError`` if the file cannot hold them."""
    ref = drive.link_position
    where = f"drive.link_position: {ref}"
    if not objs.has(ref.index, ref.sub):
        raise ConfigError(f"{where} is not an object of {objs.eds_path.name}")
    var = objs.variable(ref.index, ref.sub)
    if var.data_type != odt.INTEGER32:
        raise ConfigError(f"{where} is not an INTEGER32 in {objs.eds_path.name} (data type 0x{var.data_type:04X})")
    key = (ref.index, ref.sub)
    if key in COMPUTED - {K_POSITION}:
        raise ConfigError(f"{where} is a value the drive computes itself (the link encoder needs its own object)")
    return key


def _resolution(ref: ObjectRef | None, counts: int, objs: DriveObjects) -> dict[Key, int]:
    if ref is None or not objs.has(ref.index, ref.sub):
        return {}
    values = {(ref.index, ref.sub): counts}
    revolutions = _REVOLUTIONS.get(ref.index)
    if revolutions is not None and objs.has(*revolutions(ref.sub)):
        values[revolutions(ref.sub)] = 1
    return values


def torque_scale(drive: DriveConfig) -> tuple[Key, int]:
    """The object that scales 0x6071 / 0x6077 and its raw value (0x6076 [mN m], or a rated current [mA])."""
    if drive.torque_scale == "rated_current":
        if drive.torque_constant is None:
            raise ConfigError("drive.torque_constant: torque_scale: rated_current needs the motor's torque constant")
        ref = drive.rated_current
        return (ref.index, ref.sub), round(drive.rated_torque_mNm / drive.torque_constant)
    return (cia402.OD_RATED_TORQUE, 0), drive.rated_torque_mNm


def _peak_current(drive: DriveConfig, rated_mA: int) -> dict[Key, int]:
    """The peak current object [mA] at the least value that allows ``max_torque_permille`` of ``rated_mA``."""
    ref = drive.peak_current
    if ref is None or drive.torque_scale != "rated_current":
        return {}
    return {(ref.index, ref.sub): -(-drive.max_torque_permille * rated_mA // 1000)}


def peak_permille(drive: DriveConfig, objs: DriveObjects, values: Mapping[Key, int] | None = None) -> int | None:
    """The torque cap [per-mille of rated] that the drive's peak current sets: peak / rated current (stored values,
    ``values`` first: a write being made); None without ``drive.peak_current`` or either object."""
    ref = drive.peak_current
    if ref is None or drive.torque_scale != "rated_current":
        return None
    keys = (ref.index, ref.sub), (drive.rated_current.index, drive.rated_current.sub)
    if not all(objs.has(*key) for key in keys):
        return None
    peak, rated = ((values or {}).get(key, objs.stored(*key)) for key in keys)
    return peak * 1000 // rated if rated > 0 else 0


_INTERPOLATION_VALUE: Key = (cia402.OD_INTERPOLATION_PERIOD, cia402.INTERPOLATION_VALUE_SUB)
_INTERPOLATION_INDEX: Key = (cia402.OD_INTERPOLATION_PERIOD, cia402.INTERPOLATION_INDEX_SUB)


def _interpolation(period: float | None, objs: DriveObjects) -> dict[Key, int]:
    """0x60C2 = ``period`` [s] (value x 10^index, in the file's index where that fits) where the file has it and
    its limits allow it (else the file's value stays: a master's bring-up writes the period)."""
    keys = (_INTERPOLATION_VALUE, _INTERPOLATION_INDEX)
    if period is None or not all(objs.has(*key) for key in keys):
        return {}
    fit = cia402.interpolation_period(period, objs.file_value(*_INTERPOLATION_INDEX)) or \
        cia402.interpolation_period(period)
    if fit is None:
        return {}
    for key, value in zip(keys, fit, strict=True):
        var = objs.variable(*key)
        if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
            return {}
    return dict(zip(keys, fit, strict=True))


def interpolation_period(objs: DriveObjects, values: Mapping[Key, int] | None = None) -> float | None:
    """The cycle 0x60C2 gives [s] (value x 10^index; stored values, ``values`` first: a write being made); None
    without both sub-indices or for a value of 0 (no period set)."""
    if not (objs.has(*_INTERPOLATION_VALUE) and objs.has(*_INTERPOLATION_INDEX)):
        return None
    value, index = ((values or {}).get(key, objs.stored(*key)) for key in (_INTERPOLATION_VALUE, _INTERPOLATION_INDEX))
    return value * 10.0**index if value > 0 else None


def startup_values(drive: DriveConfig, objs: DriveObjects, period: float | None = None) -> dict[Key, int]:
    """Raw start-up values of the ``drive`` section (and 0x60C2 = ``period`` [s]), for the objects of ``objs`` that
    exist."""
    scale_key, scale = torque_scale(drive)
    values: dict[Key, int] = {
        (cia301.OD_PRODUCER_HEARTBEAT, 0): drive.heartbeat_ms,
        (cia301.OD_IDENTITY, 1): drive.vendor_id,
        (cia301.OD_IDENTITY, 2): drive.product_code,
        (cia402.OD_MAX_TORQUE, 0): drive.max_torque_permille,
        (cia402.OD_TORQUE_SLOPE, 0): drive.torque_slope_permille_s,
        scale_key: scale,
        **_peak_current(drive, scale),
        **_resolution(drive.motor_resolution, drive.motor_counts_per_rev, objs),
        **_resolution(drive.link_resolution, drive.link_counts_per_rev, objs),
        **_interpolation(period, objs),
    }
    return {key: value for key, value in values.items() if objs.has(*key)}


def supported_modes(objs: DriveObjects) -> frozenset[int]:
    """The 0x6060 values the drive accepts: 0 (no mode) and each mode whose 0x6502 bit is set (as stored now)
    and which the file's limits of 0x6060 allow; without 0x6502 only CST."""
    bits = objs.param(cia402.OD_SUPPORTED_MODES)
    bits = cia402.SUPPORTED_MODES_CST_BIT if bits is None else bits
    var = objs.variable(cia402.OD_MODES) if objs.has(cia402.OD_MODES) else None
    lo = var.min if var is not None and var.min is not None else -128
    hi = var.max if var is not None and var.max is not None else 127
    modes = {mode for mode, bit in cia402.MODE_SUPPORT_BITS.items() if bits & bit and lo <= mode <= hi}
    return frozenset({cia402.MODE_NONE, *modes})
