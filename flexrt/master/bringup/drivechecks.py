"""What bring-up reads from the drive and checks against ``drive``: identity, CST support, torque scale, encoders.

Each function reads its objects in a named step and fails in one line naming the object and what to set
(:class:`~flexrt.master.bringup.sdoaccess.DriveSdo`); an optional object the drive lacks is a note instead.

- torque scale (``drive.torque_scale``): ``rated_torque``: 0x6076 [mN m] must equal ``rated_torque_mNm``;
  ``rated_current``: the object ``drive.rated_current`` [mA] x ``drive.torque_constant`` [N m/A] must equal it to
  the nearest mN m (0x6071 / 0x6077 are then per-mille of the rated current, as on Nanotec's drives), and the
  peak current ``drive.peak_current`` [mA], where configured, must allow ``max_torque_permille`` of it (the drive
  applies at most peak current x kt, whatever 0x6071 asks: Nanotec's 0x2031);
- encoder resolutions, where configured and present: ``drive.motor_resolution`` (0x608F:1 increments per 0x608F:2
  revolutions) against ``motor_counts_per_rev``, ``drive.link_resolution`` (0x60E6:n increments per 0x60EB:n
  revolutions) against ``link_counts_per_rev``; another object is counts per revolution itself.
"""

from __future__ import annotations

from flexrt.config import DriveConfig, ObjectRef
from flexrt.errors import BringUpError
from flexrt.master.bringup.sdoaccess import DriveSdo
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c


class UnsupportedDriveError(BringUpError):
    """The drive cannot run flexrt at all (it has no cyclic synchronous torque): no setting helps, the choice of drive
    is wrong, so it is reported as bad input is (exit 2), as ``flexrt probe`` does."""

    exit_code = 2


NEEDED_402 = "a CiA 402 drive in cyclic synchronous torque needs it"
EVERY_DEVICE = "every CANopen device has it (is drive.eds this drive's file?)"


def check_identity(sdo: DriveSdo, d: DriveConfig) -> tuple[int, int, int]:
    """Device type (profile 402), vendor and product against ``drive.vendor_id`` / ``product_code``."""
    name = "read 0x1000 device type"
    device_type = sdo.read(name, cia301.OD_DEVICE_TYPE, 0, "device type", EVERY_DEVICE)
    if device_type & 0xFFFF != c.DEVICE_TYPE_402 & 0xFFFF:
        raise sdo.fail(name, f"not a CiA 402 drive: device type 0x{device_type:08X} (profile "
                       f"{device_type & 0xFFFF}, expected 402)")
    name = "read 0x1018 identity"
    vendor = sdo.read(name, cia301.OD_IDENTITY, 1, "vendor id", EVERY_DEVICE)
    product = sdo.read(name, cia301.OD_IDENTITY, 2, "product code", EVERY_DEVICE)
    if (vendor, product) != (d.vendor_id, d.product_code):
        raise sdo.fail(name, f"vendor/product 0x{vendor:08X}/0x{product:08X}, configured drive.vendor_id/"
                       f"product_code 0x{d.vendor_id:08X}/0x{d.product_code:08X}")
    return device_type, vendor, product


def check_modes(sdo: DriveSdo) -> int:
    """0x6502 says cyclic synchronous torque (bit 9); the objects of CST are there."""
    name = "read 0x6502 supported modes"
    modes = sdo.read(name, c.OD_SUPPORTED_MODES, 0, "supported drive modes",
                     "the drive does not say which modes it supports, so cyclic synchronous torque cannot be confirmed")
    if not modes & c.SUPPORTED_MODES_CST_BIT:
        raise UnsupportedDriveError(str(sdo.fail(name, f"cyclic synchronous torque not supported (0x6502 = "
                                                 f"0x{modes:08X}, bit 9 clear)")))
    for index, what in ((c.OD_CONTROLWORD, "controlword"), (c.OD_STATUSWORD, "statusword"),
                        (c.OD_MODES, "modes of operation"), (c.OD_MODES_DISPLAY, "modes of operation display"),
                        (c.OD_TARGET_TORQUE, "target torque"), (c.OD_TORQUE_ACTUAL, "torque actual value")):
        sdo.require(f"check 0x{index:04X} {what}", index, 0, NEEDED_402, what)
    return modes


def check_torque_scale(sdo: DriveSdo, d: DriveConfig) -> int | None:
    """The torque scale per ``drive.torque_scale``; returns the rated current [mA] (``rated_current`` scale)."""
    if d.torque_scale == "rated_torque":
        name = "read 0x6076 rated torque"
        rated = sdo.read(name, c.OD_RATED_TORQUE, 0, "rated torque",
                         "the drive scales torque otherwise: set drive.torque_scale: rated_current with "
                         "drive.rated_current (its motor rated current object [mA]) and drive.torque_constant")
        if rated == 0:
            raise sdo.fail(name, "0x6076 rated torque is 0 on the drive: set the motor's rated torque (drive.sdo: "
                           "[{object: '0x6076', value: <mN m>}]) or set it with the drive's tool")
        if rated != d.rated_torque_mNm:
            raise sdo.fail(name, f"rated torque {rated} mN m, configured drive.rated_torque_mNm = "
                           f"{d.rated_torque_mNm} (the torque scale must equal 0x6076)")
        return None
    ref, kt = d.rated_current, d.torque_constant or 0.0
    name = f"read {ref} rated current"
    current = sdo.read(name, ref.index, ref.sub, "rated current",
                       "set drive.rated_current to the drive's motor rated current object [mA] (CiA 402: "
                       "0x6075:0, Nanotec: 0x203B:1)")
    if current == 0:
        raise sdo.fail(name, f"{ref} rated current is 0 on the drive: set the motor's rated current (drive.sdo: "
                       f"[{{object: '{ref}', value: <mA>}}]) or set it with the drive's tool")
    torque = current * kt
    if round(torque) != d.rated_torque_mNm:
        raise sdo.fail(name, f"rated current {current} mA x drive.torque_constant {kt:g} N m/A = {torque:.1f} mN m, "
                       f"configured drive.rated_torque_mNm = {d.rated_torque_mNm} (0x6071 / 0x6077 are per-mille of "
                       f"the rated current)")
    if d.peak_current is not None:
        check_peak_current(sdo, d, current)
    return current


def check_peak_current(sdo: DriveSdo, d: DriveConfig, rated_mA: int) -> None:
    """The drive's peak current (``drive.peak_current`` [mA]) must allow ``drive.max_torque_permille`` of the rated
    current ``rated_mA``: the drive applies no more torque than peak current x kt, whatever 0x6071 asks."""
    ref = d.peak_current
    assert ref is not None
    name = f"read {ref} peak current"
    peak = sdo.read(name, ref.index, ref.sub, "peak current",
                    "set drive.peak_current to the drive's peak (max motor) current object [mA] (Nanotec: 0x2031), "
                    "or null where the drive has none")
    need = -(-d.max_torque_permille * rated_mA // 1000)  # [mA], rounded up
    if peak < need:
        kt = d.torque_constant or 0.0
        raise sdo.fail(name, f"peak current {peak} mA x drive.torque_constant {kt:g} N m/A caps the torque at "
                       f"{peak * kt:.0f} mN m ({peak * 1000 // rated_mA} per-mille of the rated current {rated_mA} "
                       f"mA), below drive.max_torque_permille = {d.max_torque_permille}: set the motor's peak current, "
                       f"at least {need} mA (drive.sdo: [{{object: '{ref}', value: <mA>}}]), or lower "
                       f"drive.max_torque_permille")


def check_resolution(sdo: DriveSdo, ref: ObjectRef | None, counts: int, which: str) -> int | None:
    """Counts per revolution of the ``which`` ("motor" / "link") encoder read from ``ref``, checked against
    ``counts`` (``drive.<which>_counts_per_rev``); None (and a note) if not read."""
    key = f"drive.{which}_counts_per_rev"
    if ref is None:
        sdo.note(f"{which} encoder resolution not read (drive.{which}_resolution: null): {key} = {counts} "
                 f"taken as configured")
        return None
    name = f"read {ref} {which} encoder resolution"
    var = sdo.optional(name, ref.index, ref.sub, f"{which} encoder resolution", f"{key} = {counts} taken as configured")
    if var is None:
        return None
    increments = sdo.read_var(name, var)
    revolutions = 1
    rev_ref = revolutions_of(ref)
    if rev_ref is not None:
        rev_var = sdo.optional(name, rev_ref.index, rev_ref.sub, f"{which} encoder revolutions",
                               f"{ref} taken as counts per revolution")
        if rev_var is not None:
            revolutions = sdo.read_var(name, rev_var)
    if revolutions <= 0 or increments % revolutions or increments // revolutions != counts:
        per = f"{increments / revolutions:g}" if revolutions > 0 else "undefined"
        raise sdo.fail(name, f"{increments} counts per {revolutions} rev ({per} per rev), configured {key} = "
                       f"{counts}: set {key} to the encoder's counts per revolution")
    return counts


def revolutions_of(ref: ObjectRef) -> ObjectRef | None:
    """The revolutions object paired with an increments object by CiA 402 (0x608F:1 -> :2, 0x60E6:n -> 0x60EB:n)."""
    if ref.index == c.OD_POSITION_ENCODER_RES and ref.sub == c.ENCODER_INCREMENTS_SUB:
        return ObjectRef(ref.index, c.ENCODER_REVOLUTIONS_SUB)
    if ref.index == c.OD_ADDITIONAL_ENCODER_INC:
        return ObjectRef(c.OD_ADDITIONAL_ENCODER_REV, ref.sub)
    return None
