"""The drive's object dictionary as the controller expects it, built in code (no EDS file needed).

The controller package does not read the emulator's EDS (``emulator/flexrt_drive.eds``): every object bring-up
touches is a standard CiA 301 / CiA 402 object, listed here with its data type. :func:`expected_od` serves the
``canopen.RemoteNode`` (named, typed access for diagnostics) and, with drive values filled in, an in-test
``LocalNode`` standing in for the drive. ``values`` maps (index, subindex) to a default raw value.
"""

from __future__ import annotations

from canopen import objectdictionary as od

from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c

U8, U16, U32, I8, I16, I32 = od.UNSIGNED8, od.UNSIGNED16, od.UNSIGNED32, od.INTEGER8, od.INTEGER16, od.INTEGER32

# index -> (name, [(subindex, name, type, access)]); subindex None = a plain variable
_VARIABLES: dict[int, tuple[str, int, str]] = {
    cia301.OD_DEVICE_TYPE: ("Device type", U32, "ro"),
    cia301.OD_ERROR_REGISTER: ("Error register", U8, "ro"),
    cia301.OD_SYNC_PERIOD: ("Communication cycle period", U32, "rw"),
    cia301.OD_PRODUCER_HEARTBEAT: ("Producer heartbeat time", U16, "rw"),
    c.OD_ABORT_CONNECTION: ("Abort connection option code", I16, "rw"),
    c.OD_CONTROLWORD: ("Controlword", U16, "rw"),
    c.OD_STATUSWORD: ("Statusword", U16, "ro"),
    c.OD_QUICK_STOP_OPTION: ("Quick stop option code", I16, "rw"),
    c.OD_MODES: ("Modes of operation", I8, "rw"),
    c.OD_MODES_DISPLAY: ("Modes of operation display", I8, "ro"),
    c.OD_POSITION_ACTUAL: ("Position actual value", I32, "ro"),
    c.OD_VELOCITY_ACTUAL: ("Velocity actual value", I32, "ro"),
    c.OD_TARGET_TORQUE: ("Target torque", I16, "rw"),
    c.OD_MAX_TORQUE: ("Max torque", U16, "rw"),
    c.OD_RATED_TORQUE: ("Motor rated torque", U32, "ro"),
    c.OD_TORQUE_ACTUAL: ("Torque actual value", I16, "ro"),
    c.OD_TORQUE_SLOPE: ("Torque slope", U32, "rw"),
    c.OD_SUPPORTED_MODES: ("Supported drive modes", U32, "ro"),
}

_RECORDS: dict[int, tuple[str, list[tuple[int, str, int, str]]]] = {
    cia301.OD_IDENTITY: ("Identity object", [(1, "Vendor-ID", U32, "ro"), (2, "Product code", U32, "ro"),
                                        (3, "Revision number", U32, "ro"), (4, "Serial number", U32, "ro")]),
    cia301.OD_CONSUMER_HEARTBEAT: ("Consumer heartbeat time", [(1, "Consumer heartbeat time 1", U32, "rw")]),
    c.OD_POSITION_ENCODER_RES: ("Position encoder resolution", [(1, "Encoder increments", U32, "rw"),
                                                                (2, "Motor revolutions", U32, "rw")]),
    c.OD_ADDITIONAL_POSITION: ("Additional position actual value", [(1, "Link position", I32, "ro")]),
    c.OD_ADDITIONAL_ENCODER_INC: ("Additional position encoder resolution - increments",
                                  [(1, "Link encoder increments", U32, "rw")]),
    c.OD_ADDITIONAL_ENCODER_REV: ("Additional position encoder resolution - revolutions",
                                  [(1, "Link encoder revolutions", U32, "rw")]),
}

RPDO_COMM, RPDO_MAP, TPDO_COMM, TPDO_MAP = cia301.RPDO_COMM, cia301.RPDO_MAP, cia301.TPDO_COMM, cia301.TPDO_MAP
PDO_COMM_SUBS = [(1, "COB-ID used by PDO", U32, "rw"), (2, "Transmission type", U8, "rw")]
PDO_MAP_ENTRIES = cia301.MAX_MAP_ENTRIES


def _var(name: str, index: int, sub: int, dtype: int, access: str, default: int | None) -> od.ODVariable:
    v = od.ODVariable(name, index, sub)
    v.data_type = dtype
    v.access_type = access
    v.default = default
    return v


def _record(d: od.ObjectDictionary, index: int, name: str, subs: list[tuple[int, str, int, str]],
            values: dict[tuple[int, int], int]) -> None:
    rec = od.ODRecord(name, index)
    rec.add_member(_var("Highest sub-index supported", index, 0, U8, "ro", max(s for s, *_ in subs)))
    for sub, sub_name, dtype, access in subs:
        rec.add_member(_var(sub_name, index, sub, dtype, access, values.get((index, sub), 0)))
    d.add_object(rec)


def expected_od(values: dict[tuple[int, int], int] | None = None, n_rpdo: int = 1, n_tpdo: int = 3
                ) -> od.ObjectDictionary:
    """An ObjectDictionary with the objects bring-up uses, PDO 1..n communication/mapping records included."""
    values = values or {}
    d = od.ObjectDictionary()
    for index, (name, dtype, access) in _VARIABLES.items():
        d.add_object(_var(name, index, 0, dtype, access, values.get((index, 0), 0)))
    for index, (name, subs) in _RECORDS.items():
        _record(d, index, name, subs, values)
    for n in range(n_rpdo):
        _record(d, RPDO_COMM + n, f"RPDO{n + 1} communication parameter", PDO_COMM_SUBS, values)
        _record(d, RPDO_MAP + n, f"RPDO{n + 1} mapping parameter", _map_subs(), values)
    for n in range(n_tpdo):
        _record(d, TPDO_COMM + n, f"TPDO{n + 1} communication parameter", PDO_COMM_SUBS, values)
        _record(d, TPDO_MAP + n, f"TPDO{n + 1} mapping parameter", _map_subs(), values)
    # the mapping sub 0 (number of mapped objects) is writable
    for n in range(n_rpdo):
        d[RPDO_MAP + n][0].access_type = "rw"
    for n in range(n_tpdo):
        d[TPDO_MAP + n][0].access_type = "rw"
    return d


def _map_subs() -> list[tuple[int, str, int, str]]:
    return [(i, f"Mapped object {i}", U32, "rw") for i in range(1, PDO_MAP_ENTRIES + 1)]
