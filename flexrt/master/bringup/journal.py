"""The writes of a bring-up, journalled so that they can be undone: what ``flexrt run --dry-run`` needs.

:class:`WriteJournal` sits in the session's SDO client (every download of bring-up, canopen's ``PdoMap.save``
included, goes through ``SdoClient.download``): before the first write of an object it uploads the value found,
then it downloads, and it keeps the last value written. :meth:`WriteJournal.restore` writes back what was found:

- objects other than PDO parameters in the reverse order of their first write;
- then each PDO touched, in the reverse order of first touch, as CiA 301 requires for a valid PDO: its COB-ID with
  bit 31 set (not valid) first, then its mapping (sub 0 = 0, the entries found, sub 0 as found), then its other
  communication entries (transmission type, ...), and its COB-ID as found last.

An object whose value could not be read before the write (write-only) is not restored, and a restore the drive
refuses is not retried: each is one line of :attr:`WriteJournal.problems`. The journal never raises in
:meth:`~WriteJournal.restore`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from canopen.sdo import SdoAbortedError

from flexrt.master.bringup.dictionary import object_name
from flexrt.protocol import cia301

Key = tuple[int, int]  # (index, sub)


@dataclass(frozen=True)
class Written:
    """One object bring-up wrote: the value found before (None: not readable), the last one written, raw bytes."""

    key: Key
    before: bytes | None
    value: bytes

    @property
    def name(self) -> str:
        return object_name(*self.key)


def as_int(data: bytes | None) -> int | None:
    return None if data is None else int.from_bytes(data, "little")


def _pdo_of(index: int) -> int | None:
    """The communication index of the PDO whose parameter ``index`` is (communication or mapping), else None."""
    if not cia301.is_pdo_parameter(index):
        return None
    comm_ranges = (cia301.RPDO_COMM, cia301.TPDO_COMM)
    for comm in comm_ranges:
        if comm <= index < comm + cia301.MAX_PDOS:
            return index
        if comm + cia301.MAP_OFFSET <= index < comm + cia301.MAP_OFFSET + cia301.MAX_PDOS:
            return index - cia301.MAP_OFFSET
    return None


class WriteJournal:
    """Journals every download of ``client`` (a canopen ``SdoClient``) from construction until :meth:`stop`."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self._download = client.download
        self.before: dict[Key, bytes | None] = {}
        self.last: dict[Key, bytes] = {}
        self.order: list[Key] = []  # first writes, in order
        self.problems: list[str] = []
        self.refused: list[Key] = []  # restores the drive refused (or that could not be made)
        client.download = self._journalled  # the instance attribute shadows the method until stop()

    def _journalled(self, index: int, subindex: int, data: bytes, force_segment: bool = False) -> None:
        key = (index, subindex)
        if key not in self.before:
            try:
                self.before[key] = bytes(self.client.upload(index, subindex))
            except SdoAbortedError:
                self.before[key] = None  # write-only, or not readable now: the write goes on, it is not restored
            self.order.append(key)
        self._download(index, subindex, data, force_segment)
        self.last[key] = bytes(data)

    def stop(self) -> None:
        """No more journalling: the client's own download again."""
        if self.client.__dict__.get("download") is not None:
            del self.client.download

    def written(self) -> list[Written]:
        """What was written (downloads the drive accepted), in the order of first write."""
        return [Written(k, self.before[k], self.last[k]) for k in self.order if k in self.last]

    # ------------------------------------------------------------------ undo

    def restore(self, only: set[Key] | None = None) -> int:
        """Write back every value found (module docstring), or those of the objects in ``only``; returns how many
        writes the restore made. :attr:`problems` and :attr:`refused` are this restore's."""
        self.stop()
        self.problems, self.refused = [], []
        written = [w for w in self.written() if only is None or w.key in only]
        plain = [w for w in written if _pdo_of(w.key[0]) is None]
        pdos: list[int] = []
        for w in written:
            comm = _pdo_of(w.key[0])
            if comm is not None and comm not in pdos:
                pdos.append(comm)
        count = 0
        for w in reversed(plain):
            count += self._put(w.key, w.before, w.value)
        for comm in reversed(pdos):
            count += self._restore_pdo(comm, {w.key: w for w in written if _pdo_of(w.key[0]) == comm})
        return count

    def differing(self) -> set[Key]:
        """The written objects whose value now (an upload) is not the one found (unreadable ones included)."""
        out = set()
        for w in self.written():
            try:
                now: bytes | None = bytes(self.client.upload(*w.key))
            except Exception:  # noqa: BLE001 - not readable: not known to be as found
                now = None
            if now is None or now != w.before:
                out.add(w.key)
        return out

    def _restore_pdo(self, comm: int, mine: dict[Key, Written]) -> int:
        cob_key = (comm, cia301.PDO_COB_ID_SUB)
        try:
            now = bytes(self.client.upload(*cob_key))
        except Exception as e:  # noqa: BLE001 - reported: the PDO is then left as bring-up set it
            self.problems.append(f"{object_name(*cob_key)} not read for the restore ({_why(e)}): PDO left as written")
            self.refused.append(cob_key)
            return 0
        found = mine[cob_key].before if cob_key in mine else now
        count = 0
        current = as_int(now) or 0
        if not current & cia301.COB_INVALID:  # a valid PDO: not valid first, before any other parameter
            now = (current | cia301.COB_INVALID).to_bytes(4, "little")
            count += self._put(cob_key, now, now)
        map_index = comm + cia301.MAP_OFFSET
        entries = sorted(k for k in mine if k[0] == map_index and k[1] > 0)
        count_key = (map_index, 0)
        if entries or count_key in mine:
            count += self._put(count_key, bytes(1), b"")
            for key in entries:
                count += self._put(key, mine[key].before, mine[key].value)
            found_count = mine[count_key].before if count_key in mine else None
            if found_count is not None:
                count += self._put(count_key, found_count, b"")
        for key in sorted(k for k in mine if k[0] == comm and k[1] != cia301.PDO_COB_ID_SUB):
            count += self._put(key, mine[key].before, mine[key].value)
        if found != now or count:
            count += self._put(cob_key, found, b"")
        return count

    def _put(self, key: Key, value: bytes | None, written: bytes) -> int:
        """Download ``value`` to ``key`` (1), or note why not (0)."""
        if value is None:
            self.problems.append(f"{object_name(*key)} was not readable before bring-up wrote "
                                 f"0x{as_int(written) or 0:X}: not restored")
            self.refused.append(key)
            return 0
        try:
            self._download(key[0], key[1], value, False)
        except Exception as e:  # noqa: BLE001 - each refusal is one line, the rest of the restore goes on
            self.problems.append(f"{object_name(*key)} not restored to 0x{as_int(value):X} ({_why(e)})")
            self.refused.append(key)
            return 0
        return 1


def _why(e: BaseException) -> str:
    if isinstance(e, SdoAbortedError):
        return f"SDO abort 0x{e.code:08X}"
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__
