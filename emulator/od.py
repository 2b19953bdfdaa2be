"""The drive's object dictionary: an EDS/DCF as canopen imports it, canopen's ``LocalNode`` as SDO server and store.

The file (``drive.eds``; default the emulator's own ``flexrt_drive.eds``) is the one description of the drive's
objects: their data types, access, PDO mappability, value limits and defaults, its PDOs and their default COB-IDs,
transmission types and mappings. It is read with canopen's ``import_od`` for the node id, so ``$NODEID+0x180``
defaults are 0x180 + node id and a DCF's ``ParameterValue`` wins over its ``DefaultValue``, as canopen's
``LocalNode`` reads them. Where the file gives no value at all, the drive still holds one
(:func:`_complete_defaults`): 0 for a number or BOOLEAN, except the device type 0x1000 (a CiA 402 servo drive,
0x00020192) and the supported drive modes 0x6502 (CST, bit 9: the emulated drive plays cyclic synchronous
torque; and the mode its 0x6060 powers on in, which a drive accepts).

Start-up values (:meth:`DriveObjects.set_startup`: the run configuration's, then the node's ``overrides``) are
written into the store at power-on and again on every NMT reset of their area, so they win over the file for the
whole run.

Stricter than canopen's ``LocalNode``: a non-zero sub-index of a VAR does not exist (abort 0x06090011), as on a
real drive. The other refusals of an access (0x06020000, 0x06090011, 0x06010001/2) are ``LocalNode``'s.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Mapping
from pathlib import Path

from canopen import LocalNode
from canopen import objectdictionary as odt
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from flexrt.errors import ConfigError
from flexrt.protocol import cia301, cia402

EDS_PATH = Path(__file__).with_name("flexrt_drive.eds")

Key = tuple[int, int]  # (index, subindex)

# objects the drive acts on or computes (the process values of :class:`~emulator.drive.DriveNode`); the link
# encoder's object is the configuration's (``drive.link_position``), see :mod:`emulator.startup`
K_ERROR_REGISTER: Key = (cia301.OD_ERROR_REGISTER, 0)
K_ERROR_CODE: Key = (cia402.OD_ERROR_CODE, 0)
K_CONTROLWORD: Key = (cia402.OD_CONTROLWORD, 0)
K_STATUSWORD: Key = (cia402.OD_STATUSWORD, 0)
K_MODES: Key = (cia402.OD_MODES, 0)
K_MODES_DISPLAY: Key = (cia402.OD_MODES_DISPLAY, 0)
K_POSITION: Key = (cia402.OD_POSITION_ACTUAL, 0)
K_VELOCITY: Key = (cia402.OD_VELOCITY_ACTUAL, 0)
K_TARGET_TORQUE: Key = (cia402.OD_TARGET_TORQUE, 0)
K_MAX_TORQUE: Key = (cia402.OD_MAX_TORQUE, 0)
K_TORQUE_ACTUAL: Key = (cia402.OD_TORQUE_ACTUAL, 0)
K_CONSUMER_HEARTBEAT: Key = (cia301.OD_CONSUMER_HEARTBEAT, 1)
K_TIME_STAMP: Key = (cia301.OD_TIME_STAMP, 0)  # [us] of the drive clock at the last SYNC's latch (files that have it)
OD_DIAGNOSTICS = 0x2000  # manufacturer object of flexrt_drive.eds only: subs 1..5 = the first five DriveCounters

# read from the drive's state, never from the store: a start-up value for one of these would never be seen
COMPUTED: frozenset[Key] = frozenset({K_ERROR_REGISTER, K_ERROR_CODE, K_STATUSWORD, K_MODES_DISPLAY, K_POSITION,
                                      K_VELOCITY, K_TARGET_TORQUE, K_TORQUE_ACTUAL, K_TIME_STAMP})

# what the drive reports where its file gives no value (numbers without one read 0)
_DRIVE_FACTS: dict[Key, int] = {(cia301.OD_DEVICE_TYPE, 0): cia402.DEVICE_TYPE_402,
                                (cia402.OD_SUPPORTED_MODES, 0): cia402.SUPPORTED_MODES_CST_BIT}


def _variables(od: odt.ObjectDictionary) -> list[ODVariable]:
    out: list[ODVariable] = []
    for index in od.indices:
        obj = od[index]
        out.extend([obj] if isinstance(obj, ODVariable) else obj.subindices.values())
    return out


def _complete_defaults(od: odt.ObjectDictionary) -> None:
    """Give every number the file leaves without ``DefaultValue`` / ``ParameterValue`` its power-on value. A 0x6502
    without one supports CST and the mode the file's 0x6060 powers on in: a drive accepts the mode it starts in
    (maxon's EPOS4 file: 0x6060 = 1, profile position, and no 0x6502 value), so a master can set it back."""
    for var in _variables(od):
        if (var.data_type in odt.NUMBER_TYPES or var.data_type == odt.BOOLEAN) and var.value is None \
                and var.default is None:
            var.default = _DRIVE_FACTS.get((var.index, var.subindex), 0)
            if (var.index, var.subindex) == (cia402.OD_SUPPORTED_MODES, 0):
                var.default |= cia402.MODE_SUPPORT_BITS.get(_power_on_mode(od), 0)


def _power_on_mode(od: odt.ObjectDictionary) -> int:
    """The 0x6060 value the file gives (0: none, or no 0x6060)."""
    var = od.get(cia402.OD_MODES)
    if not isinstance(var, ODVariable):
        return cia402.MODE_NONE
    value = var.value if var.value is not None else var.default
    return value if isinstance(value, int) else cia402.MODE_NONE


class DriveObjects(LocalNode):
    """canopen ``LocalNode`` used only as object store and SDO server, on the dictionary of ``eds`` (EDS or DCF).

    canopen's NMT slave is not used: it would start its heartbeat with ``send_periodic`` when 0x1017 is written.
    The drive node implements NMT, heartbeat, SYNC and PDOs itself and feeds SDO requests to canopen's ``sdo``
    server from its own receive loop, so no canopen thread runs in the drive. Raises ``ConfigError`` (naming
    ``drive.eds``) for a file canopen cannot read.
    """

    def __init__(self, node_id: int, eds: str | Path = EDS_PATH) -> None:
        self.eds_path = Path(eds)
        if not self.eds_path.is_file():
            raise ConfigError(f"drive.eds: no such file: {self.eds_path}")
        try:
            od = odt.import_od(str(self.eds_path), node_id)
        except Exception as e:  # configparser and canopen raise many kinds for a malformed file
            raise ConfigError(f"drive.eds: cannot read {self.eds_path}: {e}") from None
        _complete_defaults(od)
        super().__init__(node_id, od)
        self._write_callbacks.remove(self.nmt.on_write)  # no send_periodic heartbeat from canopen
        self.own = self.eds_path.resolve() == EDS_PATH.resolve()  # flexrt_drive.eds (with its 0x2000)
        self._startup: dict[Key, int] = {}

    def set_startup(self, values: Mapping[Key, int], computed: Collection[Key] = COMPUTED) -> None:
        """Check ``values`` (``ConfigError`` for one the store cannot hold or the drive would never report: an
        object in ``computed``, one the file lacks, a value outside its type or the file's limits), then apply
        them everywhere (:meth:`restore`)."""
        for (index, subindex), value in values.items():
            self._check_startup(index, subindex, value, computed)
        self._startup = dict(values)
        self.restore(cia301.ALL_AREAS)

    def _check_startup(self, index: int, subindex: int, value: int, computed: Collection[Key]) -> None:
        where = f"0x{index:04X}:{subindex:02X}"
        if (index, subindex) in computed or (self.own and index == OD_DIAGNOSTICS):
            raise ConfigError(f"start-up value {where}: computed by the drive, cannot be preset")
        try:
            var = self._find_object(index, subindex)
            var.encode_raw(value)
        except SdoAbortedError:
            raise ConfigError(f"start-up value {where}: no such object in {self.eds_path.name}") from None
        except (struct.error, TypeError, ValueError) as e:
            raise ConfigError(f"start-up value {where}: {value!r} does not fit its data type ({e})") from None
        if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
            raise ConfigError(f"start-up value {where}: {value} outside [{var.min}, {var.max}] of "
                              f"{self.eds_path.name}")

    def _find_object(self, index: int, subindex: int) -> ODVariable:
        """The OD entry; ``SdoAbortedError`` 0x06020000 (no object) or 0x06090011 (no such sub-index: also any
        sub-index but 0 of a VAR)."""
        obj = self.object_dictionary.get(index)
        if isinstance(obj, ODVariable) and subindex != 0:
            raise SdoAbortedError(cia301.ABORT_NO_SUBINDEX)
        return super()._find_object(index, subindex)

    def add_variable(self, name: str, index: int, subindex: int, data_type: int, access: str,
                     mappable: bool) -> None:
        """Give the dictionary an object it lacks (value 0): a VAR for sub-index 0, else a sub-index of a RECORD
        (made, with its sub 0, where the index is free); ``ConfigError`` where the index is a VAR already."""
        var = odt.ODVariable(name, index, subindex)
        var.data_type, var.access_type, var.pdo_mappable, var.default = data_type, access, mappable, 0
        od = self.object_dictionary
        obj = od.get(index)
        if subindex == 0 and obj is None:
            od.add_object(var)
            return
        if obj is None:
            obj = odt.ODRecord(name, index)
            count = odt.ODVariable("Highest sub-index supported", index, 0)
            count.data_type, count.access_type, count.default = odt.UNSIGNED8, "const", 0
            obj.add_member(count)
            od.add_object(obj)
        if isinstance(obj, ODVariable):
            raise ConfigError(f"0x{index:04X}:{subindex:02X}: 0x{index:04X} is a VAR in {self.eds_path.name}")
        obj.add_member(var)
        obj[0].default = max(obj[0].default or 0, subindex)

    def has(self, index: int, subindex: int = 0) -> bool:
        """The file has this object (and sub-index)."""
        try:
            self._find_object(index, subindex)
        except SdoAbortedError:
            return False
        return True

    def variable(self, index: int, subindex: int = 0) -> ODVariable:
        """The OD entry (raises ``SdoAbortedError`` if it does not exist)."""
        return self._find_object(index, subindex)

    def file_value(self, index: int, subindex: int = 0) -> int:
        """The value the file gives the object (ParameterValue, else DefaultValue, else the power-on value)."""
        var = self._find_object(index, subindex)
        return var.value if var.value is not None else var.default

    def value(self, index: int, subindex: int = 0) -> int:
        """Current raw value of an object as the master would read it (read callbacks included)."""
        var = self._find_object(index, subindex)
        return var.decode_raw(self.get_data(index, subindex))

    def stored(self, index: int, subindex: int = 0) -> int:
        """Stored raw value, bypassing read callbacks (for configuration objects)."""
        var = self._find_object(index, subindex)
        try:
            data = self.data_store[index][subindex]
        except KeyError:
            return self.file_value(index, subindex)
        return var.decode_raw(data)

    def param(self, index: int, subindex: int = 0) -> int | None:
        """:meth:`stored`, or None if the file has no such object."""
        return self.stored(index, subindex) if self.has(index, subindex) else None

    def store(self, index: int, subindex: int, value: int) -> None:
        """Write a raw value without SDO checks or write callbacks (start-up, internal state)."""
        var = self._find_object(index, subindex)
        self.data_store.setdefault(index, {})[subindex] = var.encode_raw(value)

    def restore(self, area: tuple[int, int]) -> None:
        """Forget SDO-written values with ``lo <= index <= hi`` and re-apply the start-up values there."""
        lo, hi = area
        for index in [i for i in self.data_store if lo <= i <= hi]:
            del self.data_store[index]
        for (index, subindex), value in self._startup.items():
            if lo <= index <= hi:
                self.store(index, subindex, value)
