"""The sample assembler: one cycle's raw sample from the drive's TPDOs, in the layout's order (pure, no I/O).

A sample is the TPDOs of ``drive.pdo_layout`` (:func:`flexrt.master.pdomap.sample_pdos`) that the drive sends on
one SYNC, in the order it sends them: TPDO1, TPDO2, TPDO3 (``standard``) or TPDO1 alone (``compact``). A TPDO of an
earlier cycle is never used as this cycle's:

* **before the SYNC** - offered before :meth:`SampleAssembler.start`: the inbox starts the sample at the echo of
  this cycle's SYNC, so everything the bus carried before that SYNC is refused whatever its timestamp
  (:mod:`flexrt.master.cycle.ownframes`);
* **stale** - its bus timestamp is older than this cycle's SYNC (and less than 1 s old: only stamps on the host's
  ``time.time()`` clock are compared, as socketcan, virtual and python-can-remote give them);
* **late** - a later TPDO without all its predecessors (the tail of an earlier cycle), or a TPDO1 while one is
  already in (the sample restarts from it: what came before was an earlier cycle's);

Those frames are reported as ``FLAG_LATE_FRAME``; a TPDO whose length is not its layout's as ``FLAG_BAD_FRAME``
(neither is used). The raw values are integers in :attr:`SampleAssembler.values`, one slot per
:data:`~flexrt.master.pdomap.SAMPLE_FIELDS` (``pdomap.SW``, ``pdomap.Q2``, ...): preallocated and rewritten in place,
valid while ``SampleAssembler.complete``.
"""

from __future__ import annotations

from flexrt.master import pdomap
from flexrt.master.records import FLAG_BAD_FRAME, FLAG_LATE_FRAME

STALE_WINDOW = 1.0  # [s] a bus timestamp older than the SYNC by less than this is compared (host clock stamps)


class SampleAssembler:
    """Assembles the TPDOs of ``layout`` from drive ``node_id`` into one sample per cycle.

    Per cycle the caller calls :meth:`reset` (cycle start), offers the frames received before its SYNC (refused),
    calls :meth:`start` with the SYNC's time (its echo's bus stamp, or its send time), then offers the frames
    received after it until :attr:`complete`.
    """

    def __init__(self, node_id: int, layout: str = "standard") -> None:
        pdos = pdomap.sample_pdos(node_id, layout)
        # COB-ID -> (its bit, the bits of the TPDOs that must precede it, DLC, unpack, sample slots)
        self._tpdo = {p.cob_id: (1 << j, (1 << j) - 1, p.layout.size, p.layout.unpack_from, p.fields)
                      for j, p in enumerate(pdos) if p.layout is not None}
        self.cob_ids = tuple(self._tpdo)
        self._all = (1 << len(pdos)) - 1
        self._got = 0  # bits of the TPDOs gathered so far (in order)
        self.has_motor = any(pdomap.Q1 in p.fields for p in pdos)  # the layout samples the motor encoder
        self.has_motor_velocity = any(pdomap.DQ1 in p.fields for p in pdos)  # ... and its velocity (standard)
        self.values = [0] * len(pdomap.SAMPLE_FIELDS)  # raw values of this cycle's TPDOs (pdomap slots)
        self.sync_time = 0.0  # [s, host time.time()] this cycle's SYNC send time
        self.complete = False  # every TPDO of the sample is in (since reset / start): values is this sample
        self.started = False  # start() was called this cycle: TPDOs are taken

    def reset(self) -> None:
        """A new cycle: nothing gathered, nothing taken before :meth:`start`."""
        self._got = 0
        self.complete = False
        self.started = False

    def start(self, sync_time: float) -> None:
        """This cycle's SYNC is on the bus at host time ``sync_time`` [s]: the sample starts empty, and TPDOs are
        taken from now on."""
        self._got = 0
        self.complete = False
        self.started = True
        self.sync_time = sync_time

    def offer(self, cob_id: int, data: bytes | bytearray, timestamp: float) -> int | None:
        """One received data frame: None if ``cob_id`` is not a TPDO of the sample; otherwise the record flags it
        raises, 0 if it was used cleanly (``FLAG_LATE_FRAME`` also when a TPDO1 restarted the sample and was
        used: see the module docstring)."""
        tpdo = self._tpdo.get(cob_id)
        if tpdo is None:
            return None
        bit, before, size, unpack, fields = tpdo
        if len(data) != size:
            return FLAG_BAD_FRAME
        sent = self.sync_time
        if not self.started or sent - STALE_WINDOW < timestamp < sent or (before and self._got != before):
            return FLAG_LATE_FRAME  # before the SYNC, stale, or a later TPDO without its predecessors
        flags = FLAG_LATE_FRAME if not before and self._got else 0  # a second first TPDO
        values = self.values
        for slot, value in zip(fields, unpack(data), strict=True):
            values[slot] = value
        self._got = got = before | bit
        self.complete = got == self._all
        return flags

