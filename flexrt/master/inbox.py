"""The control loop's receive side: each frame of the loop's bus to the sample assembler or to its watchdog.

The loop's bus is filtered to the drive's sample TPDOs, EMCY and heartbeat (:func:`loop_filters`).
:class:`Inbox` reads it twice per cycle: :meth:`Inbox.drain` takes what is queued before the SYNC goes out (never
this cycle's sample), :meth:`Inbox.collect` receives the sample until a deadline. A frame that ends the run (an EMCY,
an error frame, the drive leaving NMT operational) ends the read and is returned as a
:class:`~flexrt.master.watchdogs.Stop`; the loop decides when to raise it. Bad and late frames are counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from flexrt.bus.resolve import exact_filters
from flexrt.master import pdomap, watchdogs
from flexrt.master.records import FLAG_BAD_FRAME
from flexrt.master.sample import SampleAssembler
from flexrt.master.watchdogs import Stop
from flexrt.protocol import cia301, codec


def loop_filters(node_id: int, layout: str = "standard") -> list[dict]:
    """Receive filters of the cycle's Bus: exactly the sample's TPDOs (``layout``), EMCY and heartbeat of the
    drive."""
    return exact_filters([p.cob_id for p in pdomap.sample_pdos(node_id, layout)]
                         + [cia301.EMCY_BASE + node_id, cia301.HEARTBEAT_BASE + node_id])


class Inbox:
    """The frames of drive ``node_id`` (TPDOs of ``layout``) on ``bus``; ``clock`` [s] is the loop's clock.

    Per cycle :attr:`flags` collects ``FLAG_BAD_FRAME`` / ``FLAG_LATE_FRAME``; :attr:`bad_frames` and
    :attr:`late_frames` count them over the run. :attr:`last_heartbeat` [s, loop clock] is when the drive's
    heartbeat was last heard; :attr:`operational_seen` whether the drive was seen NMT operational (a heartbeat
    saying so, or a complete sample).
    """

    def __init__(self, bus: can.BusABC, node_id: int, layout: str, clock: Callable[[], float],
                 wall: Callable[[], float] = time.time) -> None:
        self.bus = bus
        self.node_id = node_id
        self.clock = clock
        self._wall = wall  # the clock of the buses' frame timestamps (host time)
        self.sample = SampleAssembler(node_id, layout)
        self.emcy_id = cia301.EMCY_BASE + node_id
        self.heartbeat_id = cia301.HEARTBEAT_BASE + node_id
        self.flags = 0
        self.bad_frames = 0
        self.late_frames = 0
        self.last_heartbeat = clock()
        self.operational_seen = False
        self.sample_time = 0.0  # [s, loop clock] when the last complete sample's final TPDO reached the bus

    def begin(self) -> None:
        """A new cycle: no flags, nothing of the sample gathered."""
        self.flags = 0
        self.sample.reset()

    def drain(self, stopping: bool) -> Stop | None:
        """Handle every frame queued now, then start this cycle's sample (the SYNC goes out next).

        The first stop ends the drain and is returned (the sample is then not started) - unless ``stopping``:
        in the stop sequence nothing may hold its SYNC back, and every frame is read.
        """
        recv = self.bus.recv
        while True:
            msg = recv(0.0)
            if msg is None:
                break
            stop = self._read(msg, stopping)
            if stop is not None and not stopping:
                return stop
        late = self.sample.start(self._wall())  # anything gathered so far was an earlier cycle's
        if late:
            self._count(late)
        return None

    def collect(self, until: float, stopping: bool) -> Stop | None:
        """Receive until the sample is complete or until ``until`` [s, loop clock]; a stop ends it at once."""
        recv, clock, sample = self.bus.recv, self.clock, self.sample
        while not sample.complete:
            remaining = until - clock()
            msg = recv(remaining if remaining > 0.0 else 0.0)
            if msg is None:
                if remaining <= 0.0:
                    break
                continue
            stop = self._read(msg, stopping)
            if stop is not None:
                return stop
            if sample.complete:
                self.sample_time = self._received_at(msg)
        return None

    def _read(self, msg: can.Message, stopping: bool) -> Stop | None:
        aid = msg.arbitration_id
        if msg.is_error_frame:
            return watchdogs.error_frame(aid, msg.data)
        data = msg.data
        if msg.is_remote_frame or msg.is_extended_id:
            self._count(FLAG_BAD_FRAME)
            return None
        flags = self.sample.offer(aid, data, msg.timestamp)
        if flags is not None:
            if flags:
                self._count(flags)
            if self.sample.complete:  # TPDOs flow only in NMT operational
                self.operational_seen = True
            return None
        if aid == self.emcy_id:
            if len(data) != codec.EMCY.size:
                self._count(FLAG_BAD_FRAME)
                return None
            code, register, _ = codec.EMCY.unpack_from(data)
            return watchdogs.emcy(self.node_id, code, register)
        if aid == self.heartbeat_id:
            if len(data) != codec.HEARTBEAT.size:
                self._count(FLAG_BAD_FRAME)
                return None
            self.last_heartbeat = self.clock()
            state = data[0] & 0x7F  # bit 7: reserved (node guarding's toggle bit)
            if state == cia301.HB_OPERATIONAL:
                self.operational_seen = True
                return None
            return None if stopping else watchdogs.nmt_state(self.node_id, state, self.operational_seen)
        self._count(FLAG_BAD_FRAME)
        return None

    def _count(self, flags: int) -> None:
        """Count a bad or a late frame."""
        if flags & FLAG_BAD_FRAME:
            self.bad_frames += 1
        else:
            self.late_frames += 1
        self.flags |= flags

    def _received_at(self, msg: can.Message) -> float:
        """When ``msg`` reached the bus, on the loop clock: its bus timestamp (socketcan: the kernel's receive
        stamp, SO_TIMESTAMP, on ``time.time()``'s clock) moved back by its age; the dequeue time if the bus does
        not stamp on the host clock. Measured from the dequeue, sample-to-command would hide the receive wake-up
        (see docs/design.md)."""
        now = self.clock()
        age = self._wall() - msg.timestamp
        if 0.0 < age < 1.0:
            return now - age
        return now
