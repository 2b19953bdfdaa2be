"""What the drive has: its object dictionary, read from its EDS/DCF or learnt over SDO.

:class:`DriveDictionary` answers bring-up's questions - does object (index, sub) exist, what is its data type, is it
PDO-mappable, which RPDOs / TPDOs does the drive have - and holds the ``canopen.ObjectDictionary`` of the session's
``RemoteNode``, so that canopen's typed SDO access and its PDO maps work on it either way:

- **from the drive's EDS/DCF** (``drive.eds``): canopen's import, what the file says, without an SDO upload to find
  out. One repair: a PDO mapping parameter the file declares as an ARRAY (ObjectType 0x8) is re-declared as a RECORD
  with the same sub-indices, since canopen's ``PdoMap.save`` iterates an ARRAY's entries up to its sub 0 right after
  setting sub 0 to 0, and so writes no mapping entry at all (canopen 2.4.1, checked in the tests).
- **learnt over SDO** (no file): the dictionary starts empty. The first question about an object uploads it once:
  an abort 0x06020000 / 0x06090011 (:data:`~flexrt.protocol.cia301.ABSENT_ABORTS`) means absent, any other abort
  (write-only, ...) or data means present. A present object is added with its CiA 301 / 402 data type, or the type
  the caller states (the link encoder is INTEGER32 by contract), or by its length (unsigned). Mappability is then
  unknown (:meth:`DriveDictionary.mappable` is None): the drive says so when mapping (abort 0x06040041). PDOs are
  counted by probing 0x1400 + n / 0x1800 + n until the first absent one.

Timeouts and other SDO errors are raised (the caller's bring-up step turns them into its one line).
"""

from __future__ import annotations

from collections.abc import Callable

import canopen
from canopen import objectdictionary as odt
from canopen.sdo import SdoAbortedError

from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c

Upload = Callable[[int, int], bytes]  # (index, sub) -> data; raises SdoAbortedError / SdoCommunicationError
_UNSIGNED_BY_SIZE = {1: cia301.DT_UNSIGNED8, 2: cia301.DT_UNSIGNED16, 4: cia301.DT_UNSIGNED32}


def standard_type(index: int, sub: int) -> int | None:
    """The CiA 301 / 402 data type of an object flexrt knows, None for others."""
    return cia301.object_type(index, sub) or c.object_type(index, sub)


def object_name(index: int, sub: int = 0) -> str:
    """``0x60E4:1`` (the form the config takes)."""
    return f"0x{index:04X}:{sub}"


class DriveDictionary:
    """The drive's objects; ``path`` the EDS/DCF they come from, or None (learnt over SDO once :meth:`attach`-ed)."""

    def __init__(self, od: odt.ObjectDictionary, path: str | None = None) -> None:
        self.od = od
        self.path = path
        self._upload: Upload | None = None
        self._absent: set[tuple[int, int]] = set()
        self._pdo_numbers: dict[bool, list[int]] = {}

    @classmethod
    def from_eds(cls, path: str, node_id: int) -> DriveDictionary:
        """The dictionary of the EDS/DCF at ``path`` (``$NODEID`` = ``node_id``); raises what canopen raises."""
        od = canopen.import_od(path, node_id)
        for index in list(od.indices):
            obj = od[index]
            if isinstance(obj, odt.ODArray) and cia301.is_pdo_parameter(index):
                od.add_object(_as_record(obj))
        return cls(od, path)

    @classmethod
    def empty(cls) -> DriveDictionary:
        """No file: every object is learnt over SDO, once :meth:`attach` gave the upload."""
        return cls(odt.ObjectDictionary())

    @property
    def from_file(self) -> bool:
        return self.path is not None

    def attach(self, upload: Upload) -> None:
        """Learn what is not known over ``upload`` (only without a file: a file is the drive's description)."""
        if not self.from_file:
            self._upload = upload

    # ------------------------------------------------------------------ questions

    def variable(self, index: int, sub: int = 0, data_type: int | None = None) -> odt.ODVariable | None:
        """The object, or None if the drive does not have it (``data_type``: its type if learnt now)."""
        var = self._lookup(index, sub)
        if var is not None or self._upload is None or (index, sub) in self._absent:
            return var
        try:
            data: bytes | None = self._upload(index, sub)
        except SdoAbortedError as e:
            if e.code in cia301.ABSENT_ABORTS:
                self._absent.add((index, sub))
                return None
            data = None  # there, but not readable now
        dt = data_type or standard_type(index, sub) or _UNSIGNED_BY_SIZE.get(len(data or b""), cia301.DT_UNSIGNED32)
        return self._add(index, sub, dt)

    def has(self, index: int, sub: int = 0) -> bool:
        return self.variable(index, sub) is not None

    def mappable(self, index: int, sub: int = 0) -> bool | None:
        """PDO-mappable as the file says; None without a file (the drive decides when mapping)."""
        var = self._lookup(index, sub)
        return None if var is None or not self.from_file else bool(var.pdo_mappable)

    def subs(self, index: int) -> list[int]:
        """The sub-indices 1.. of a structured object the file lists (empty without a file or for a VAR)."""
        obj = self.od.get(index) if self.from_file else None
        return [s for s in sorted(obj.subindices) if s] if isinstance(obj, odt.ODRecord | odt.ODArray) else []

    def pdo_numbers(self, receive: bool) -> list[int]:
        """The drive's RPDO (``receive``) or TPDO numbers (1-based): those of the file, or probed 1, 2, ... until
        the first absent communication parameter; each one's parameters are declared for canopen's PDO maps."""
        if receive not in self._pdo_numbers:
            base = cia301.RPDO_COMM if receive else cia301.TPDO_COMM
            numbers = []
            for n in range(cia301.MAX_PDOS):
                if self.variable(base + n, cia301.PDO_COB_ID_SUB) is not None:
                    numbers.append(n + 1)
                    self._declare_pdo(base + n)
                elif not self.from_file:
                    break
            self._pdo_numbers[receive] = numbers
        return self._pdo_numbers[receive]

    # ------------------------------------------------------------------ inside

    def _lookup(self, index: int, sub: int) -> odt.ODVariable | None:
        obj = self.od.get(index)
        if isinstance(obj, odt.ODVariable):
            return obj if sub == 0 else None
        if isinstance(obj, odt.ODRecord | odt.ODArray):
            return obj.subindices.get(sub)
        return None

    def _add(self, index: int, sub: int, data_type: int) -> odt.ODVariable | None:
        """Declare a learnt object: a VAR for sub 0 of an object not known to have subs, else a RECORD member."""
        var = odt.ODVariable(object_name(index, sub), index, sub)
        var.data_type = data_type
        var.access_type = "rw"  # unknown: the drive refuses what it does not allow
        var.pdo_mappable = True  # unknown: the drive refuses what it cannot map
        obj = self.od.get(index)
        if obj is None and sub == 0 and not (cia301.is_structured(index) or c.is_structured(index)):
            self.od.add_object(var)
            return var
        if isinstance(obj, odt.ODVariable):
            return None  # a VAR has no sub-indices
        if obj is None:
            obj = odt.ODRecord(f"0x{index:04X}", index)
            self.od.add_object(obj)
        obj.add_member(var)
        return var

    def _declare_pdo(self, comm: int) -> None:
        """Communication (subs 0-2) and mapping parameters (subs 0-8) of the PDO at ``comm``, as CiA 301 types them
        (learnt dictionaries only: a file declares its own)."""
        if self.from_file:
            return
        for index, subs in ((comm, range(3)), (comm + cia301.MAP_OFFSET, range(cia301.MAX_MAP_ENTRIES + 1))):
            for sub in subs:
                if self._lookup(index, sub) is None:
                    self._add(index, sub, cia301.object_type(index, sub) or cia301.DT_UNSIGNED32)


def _as_record(array: odt.ODArray) -> odt.ODRecord:
    record = odt.ODRecord(array.name, array.index)
    for var in array.subindices.values():
        record.add_member(var)
    return record
