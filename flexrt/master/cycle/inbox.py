"""The control loop's receive side: each frame of the loop's bus to the sample assembler or to its watchdog.

The loop's bus is filtered to the drive's sample TPDOs, EMCY and heartbeat, and to the COB-IDs the loop itself
sends on (SYNC, the drive's RPDO1, NMT) plus the drive's SDO channel (:func:`loop_filters`); it is opened with
``receive_own_messages``, so the loop sees its own frames in bus order (:mod:`flexrt.master.cycle.ownframes`).
:class:`Inbox` reads it twice per cycle: :meth:`Inbox.drain` takes what is queued before the SYNC goes out (never
this cycle's sample), :meth:`Inbox.collect` receives the sample until a deadline.

**Freshness.** With the echo (``echo=True``) the sample starts at the echo of this cycle's SYNC: a TPDO that the
bus carried before that SYNC answers an earlier one and is refused, whatever its timestamp. A drive answers a SYNC
within its own cycle or not at all (the emulator drops the answer to a SYNC it got to late, as a real drive's
hard real-time sampling never answers old SYNCs in a burst), so what follows the echo is this SYNC's answer. A bus
that echoes nothing (the first :data:`ECHO_GRACE` SYNCs bring no echo) falls back to comparing receive stamps with
the SYNC's send time, and :attr:`Inbox.note` says so.

A frame that ends the run (an EMCY, an error frame, the drive leaving NMT operational, a frame on an own COB-ID
that this loop did not send) ends the read and is returned as a :class:`~flexrt.master.cycle.watchdogs.Stop`; the loop
decides when to raise it. Bad and late frames are counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from flexrt.bus.resolve import exact_filters
from flexrt.master import pdomap
from flexrt.master.cycle import watchdogs
from flexrt.master.cycle.ownframes import OwnFrames
from flexrt.master.cycle.sample import SampleAssembler
from flexrt.master.cycle.watchdogs import Stop
from flexrt.master.records import FLAG_BAD_FRAME
from flexrt.protocol import cia301, codec

ECHO_GRACE = 3  # SYNCs sent without any echo before the inbox falls back to receive stamps
EMPTY_READS = 64  # Nones in a row from recv(0) that make the queue empty for discard_queued


def loop_filters(node_id: int, layout: str = "standard") -> list[dict]:
    """Receive filters of the cycle's Bus: exactly the sample's TPDOs (``layout``), EMCY and heartbeat of the
    drive, and the COB-IDs watched for own echoes and foreign traffic
    (:class:`~flexrt.master.cycle.ownframes.OwnFrames`)."""
    return exact_filters([p.cob_id for p in pdomap.sample_pdos(node_id, layout)]
                         + [cia301.EMCY_BASE + node_id, cia301.HEARTBEAT_BASE + node_id]
                         + list(OwnFrames(node_id).watched))


class Inbox:
    """The frames of drive ``node_id`` (TPDOs of ``layout``) on ``bus``; ``clock`` [s] is the loop's clock.

    ``own`` is the echo accounting the loop's :class:`~flexrt.master.cycle.outbox.Outbox` reports its sends to;
    ``echo``: the bus echoes own frames (the sample starts at the SYNC's echo; see the module docstring). Per cycle
    :attr:`flags` collects ``FLAG_BAD_FRAME`` / ``FLAG_LATE_FRAME``; :attr:`bad_frames` and :attr:`late_frames` count
    them over the run. :attr:`last_heartbeat` [s, loop clock] is when the drive's heartbeat was last heard;
    :attr:`operational_seen` whether the drive was seen NMT operational (a heartbeat saying so, or a complete sample).
    """

    def __init__(self, bus: can.BusABC, node_id: int, layout: str, clock: Callable[[], float],
                 wall: Callable[[], float] = time.time, own: OwnFrames | None = None, echo: bool = True) -> None:
        self.bus = bus
        self.own = own or OwnFrames(node_id)
        self.echo = echo
        self.note = ""  # why the freshness evidence is weaker than bus order, if it is
        self.node_id = node_id
        self.clock = clock
        self._wall = wall  # the clock of the buses' frame timestamps (host time)
        self.sample = SampleAssembler(node_id, layout)
        self._watched = frozenset(self.own.watched)
        self._syncs_before = 0  # SYNCs sent before this cycle's
        self.suspect = False  # the last cycle's sample never came complete
        self._begun = False
        self.emcy_id = cia301.EMCY_BASE + node_id
        self.heartbeat_id = cia301.HEARTBEAT_BASE + node_id
        self.flags = 0
        self.bad_frames = 0
        self.late_frames = 0
        self.last_heartbeat = clock()
        self.operational_seen = False
        self.sample_time = 0.0  # [s, loop clock] when the last complete sample's final TPDO reached the bus
        self.sync_echo_at = float("nan")  # [s, loop clock] when this cycle's SYNC echo reached the bus (NaN: none)

    def discard_queued(self) -> int:
        """Drop every frame queued before the loop starts (the bring-up's SDO and NMT traffic, its own frames on
        the loop's watched COB-IDs); returns how many. Once, before the first cycle: ``recv(0)`` gives None also
        for a frame that a bus filtering in Python (virtual) reads and drops, so an empty queue is taken only
        after :data:`EMPTY_READS` Nones in a row."""
        n = empty = 0
        while empty < EMPTY_READS:
            if self.bus.recv(0.0) is None:
                empty += 1
            else:
                n += 1
                empty = 0
        return n

    def begin(self) -> None:
        """A new cycle: no flags, nothing of the sample gathered; its SYNC not sent yet. The first drops what was
        queued before it (the bring-up's traffic is not the loop's)."""
        if not self._begun:
            self._begun = True
            self.discard_queued()
        self.flags = 0
        self.suspect = not self.sample.complete  # the last cycle's answer never came: it may come in this one
        self.sync_echo_at = float("nan")
        self.sample.reset()
        self._syncs_before = self.own.syncs_sent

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
        if not self.echo:
            self.sample.start(self._wall())  # receive stamps only: the SYNC goes out now
        return None

    def no_echo(self) -> None:
        """The bus echoes nothing: fall back to receive stamps (and any frame on an own COB-ID is foreign)."""
        if self.echo and not self.own.syncs_echoed and self.own.syncs_sent >= ECHO_GRACE:
            self.echo = False
            self.own.marks_own = True
            self.note = (f"the bus did not echo this controller's own frames (no receive_own_messages) in the "
                         f"first {ECHO_GRACE} SYNCs: sample freshness rests on receive stamps only")

    def collect(self, until: float, stopping: bool) -> Stop | None:
        """Receive until the sample is complete or until ``until`` [s, loop clock]; a stop ends it at once.

        After a cycle whose sample never came (:attr:`suspect`) it receives until ``until`` in any case and keeps
        the last sample: the drive answers in order, so when the late answer to the last SYNC lands just after
        this SYNC (a bus or a drive that stalled near the period's end), this SYNC's own answer follows it and
        replaces it (the first is counted late; docs/design.md, "Sample freshness")."""
        recv, clock, sample = self.bus.recv, self.clock, self.sample
        wait = self.suspect
        while wait or not sample.complete:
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
        if aid in self._watched:
            return self._own_or_foreign(msg, stopping)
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

    def _own_or_foreign(self, msg: can.Message, stopping: bool) -> Stop | None:
        """A frame on a COB-ID the loop sends on: its own echo (the SYNC's starts the sample) or a foreign one."""
        own = self.own
        if not own.own(msg):
            return None if stopping else watchdogs.foreign_frame(own.describe(msg))
        if (msg.arbitration_id == cia301.SYNC_ID and self.echo and own.newest_sync_echoed
                and own.syncs_sent > self._syncs_before and not self.sample.started):
            self.sample.start(msg.timestamp)  # the echo of this cycle's SYNC (a late echo of the last one is not)
            self.sync_echo_at = self._received_at(msg)  # its bus stamp: the sample's instant (cycle.stamps)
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
