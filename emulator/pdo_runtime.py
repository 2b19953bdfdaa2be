"""Process data at run time: RPDO reception (pending until SYNC), the RPDO watchdog, TPDO transmission on SYNC.

The layouts come from the object dictionary (:mod:`emulator.pdo`: the file's PDOs, as configured) and are re-read
at boot-up and when the node enters NMT Operational (PDO parameters can be written only in Pre-operational).
Values are raw integers keyed by (index, subindex), in the node's process values ``pv``; a TPDO that maps an
object the drive does not compute sends its stored value, an RPDO's values for such objects go into ``pv``.

Transmission types (CiA 301): an RPDO of type 0..240 is held and applied at the next SYNC (only the newest one
received since the previous SYNC counts), 254/255 at once. A TPDO of type 1..240 goes out at every n-th SYNC;
0 and 254/255 at a SYNC whose payload differs from the last one sent.
"""

from __future__ import annotations

from collections.abc import Callable

from emulator import pdo
from emulator.counters import DriveCounters
from emulator.emcy import EmcyProducer
from emulator.od import DriveObjects, Key
from flexrt.protocol import cia301

Received = tuple[tuple[Key, ...], tuple[int, ...]]  # mapped objects and their raw values, in payload order


class PdoRuntime:
    """The RPDOs and TPDOs of one node. ``timeout_periods``: SYNCs without a valid RPDO before the watchdog fires.

    ``send(cob_id, payload)`` puts a frame on the bus; ``emcy`` reports a wrong RPDO length (EMCY 0x8210, once
    per episode of bad frames); ``counters`` counts valid and malformed RPDOs.
    """

    def __init__(self, objs: DriveObjects, pv: dict[Key, int], send: Callable[[int, bytes], None],
                 emcy: EmcyProducer, counters: DriveCounters, timeout_periods: int) -> None:
        self._objs = objs
        self._pv = pv
        self._send = send
        self._emcy = emcy
        self._counters = counters
        self.timeout_periods = timeout_periods
        self.rpdos: list[pdo.PdoLayout] = []
        self.tpdos: list[pdo.PdoLayout] = []
        self._tpdo_count: list[int] = []
        self._tpdo_last: list[bytes | None] = []
        self._pending: Received | None = None
        self._seen = False  # a valid RPDO arrived since the last SYNC
        self._bad = False  # in an episode of malformed RPDOs
        self._alarm = False
        self._syncs_without = 0

    def load(self) -> None:
        """Read the RPDO/TPDO communication and mapping parameters from the OD (EDS defaults until remapped)."""
        self.rpdos = pdo.read_pdos(self._objs, receive=True)
        self.tpdos = pdo.read_pdos(self._objs, receive=False)
        self._tpdo_count = [0] * len(self.tpdos)
        self._tpdo_last = [None] * len(self.tpdos)

    def enter_operational(self) -> None:
        """NMT Operational: layouts re-read, nothing pending, the watchdog counts from the next SYNC."""
        self.load()
        self._pending = None
        self._seen = False
        self._syncs_without = 0

    def drop_pending(self) -> None:
        """Forget an RPDO held for the next SYNC (NMT state change, reset)."""
        self._pending = None

    def receive(self, layout: pdo.PdoLayout, data: bytes) -> Received | None:
        """An RPDO frame for ``layout``: the values to apply now (event-driven type), or None (held for the
        SYNC, or malformed: counted, EMCY 0x8210 at the first of an episode, not applied)."""
        if len(data) != layout.size:
            self._counters.malformed_rpdos += 1
            if not self._bad:
                self._bad = True
                self._emcy.emit(cia301.EMCY_PDO_LENGTH)
            return None
        self._bad = False
        values = layout.codec.unpack(bytes(data))
        self._counters.rpdos += 1
        self._seen = True
        self._alarm = False
        if layout.synchronous:
            self._pending = (layout.keys, values)
            return None
        return layout.keys, values

    def take_pending(self) -> Received | None:
        """At SYNC: the RPDO values held since the previous SYNC (then forgotten), or None."""
        rx, self._pending = self._pending, None
        return rx

    def watch(self, enabled: bool) -> bool:
        """At SYNC: count SYNCs without a valid RPDO; True once when, ``enabled`` with an RPDO configured, they
        reach ``timeout_periods`` (re-armed by the next valid RPDO or :meth:`rearm`)."""
        if self._seen:
            self._syncs_without = 0
        else:
            self._syncs_without += 1
        self._seen = False
        expected = any(layout.enabled for layout in self.rpdos)
        if expected and enabled and not self._alarm and self._syncs_without >= self.timeout_periods:
            self._alarm = True
            return True
        return False

    def rearm(self) -> None:
        """Operation enabled: the RPDO watchdog starts counting afresh."""
        self._alarm = False
        self._syncs_without = 0

    def transmit(self) -> None:
        """At SYNC: the enabled TPDOs, in order, packed from ``pv`` (else the store) as mapped."""
        pv, stored = self._pv, self._objs.stored
        for i, layout in enumerate(self.tpdos):
            if not layout.enabled:
                continue
            t = layout.transmission_type
            payload = layout.codec.pack(*[pv[k] if k in pv else stored(*k) for k in layout.keys])
            if 1 <= t <= cia301.TRANSMISSION_SYNC_MAX:
                self._tpdo_count[i] += 1
                if self._tpdo_count[i] < t:
                    continue
                self._tpdo_count[i] = 0
            elif payload == self._tpdo_last[i]:  # 0 (acyclic synchronous), 254/255: on change, checked at SYNC
                continue
            self._tpdo_last[i] = payload
            self._send(layout.cob_id, payload)
