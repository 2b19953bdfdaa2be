"""Bus order and foreign traffic: which frames on the loop's own COB-IDs are its own, and which are another node's.

The loop's bus is opened with ``receive_own_messages``: every frame the loop sends comes back to it in **bus
order**, interleaved with everyone else's frames exactly as they sat on the bus (socketcan: the kernel's echo,
after the frame went out; the embedded hub: its echo, in the hub's forwarding order; python-can's virtual bus
likewise). The echo of this cycle's SYNC is therefore the boundary of the sample: a TPDO received before it answers
an earlier SYNC, whatever its timestamp says (:mod:`flexrt.master.cycle.inbox`).

:class:`OwnFrames` tells an echo from a foreign frame on the same COB-ID (SYNC, the drive's RPDO1, NMT; the drive's
SDO channel, which the loop never uses):

* a bus that marks frames (socketcan, virtual: ``Message.is_rx`` is False on an echo) says so per frame;
* a bus that does not (the embedded hub) is checked by count: a frame on an own COB-ID with no echo outstanding is
  foreign. A foreign frame that arrives while an echo is outstanding is taken for it; the real echo then has none
  outstanding and is reported, one frame later. So a second SYNC producer or an intruder on RPDO1 is found within
  a cycle or two either way.

Nothing allocates per frame: the counts are plain ints in preallocated slots.
"""

from __future__ import annotations

import can

from flexrt.protocol import cia301

SLOT_SYNC, SLOT_RPDO, SLOT_NMT = 0, 1, 2


class OwnFrames:
    """The echo accounting of the loop that drives ``node_id``.

    :meth:`sent` after each successful transmit of SYNC, RPDO1 or NMT; :meth:`own` for each received frame on
    one of :attr:`watched` COB-IDs. :attr:`syncs_sent` / :attr:`syncs_echoed` count this loop's SYNCs; the sample
    of a cycle starts when they are equal (the echo of the newest SYNC is in).
    """

    def __init__(self, node_id: int) -> None:
        self.rpdo_id = cia301.RPDO1_BASE + node_id
        self.sdo_ids = (cia301.SDO_RX_BASE + node_id, cia301.SDO_TX_BASE + node_id)
        self._slot = {cia301.SYNC_ID: SLOT_SYNC, self.rpdo_id: SLOT_RPDO, cia301.NMT_ID: SLOT_NMT}
        self.watched = (*self._slot, *self.sdo_ids)
        self._pending = [0, 0, 0]  # echoes outstanding per slot
        self.marks_own = False  # the bus marks echoes (is_rx False): seen on the first echo
        self.syncs_sent = 0
        self.syncs_echoed = 0
        self.foreign = 0  # foreign frames seen on own COB-IDs

    def sent(self, cob_id: int) -> None:
        """A frame on ``cob_id`` went out (its echo is now outstanding)."""
        slot = self._slot[cob_id]
        self._pending[slot] += 1
        if slot == SLOT_SYNC:
            self.syncs_sent += 1

    def own(self, msg: can.Message) -> bool:
        """True if ``msg`` (a frame on a watched COB-ID) is the echo of one this loop sent; False: another node's
        (counted in :attr:`foreign`)."""
        slot = self._slot.get(msg.arbitration_id)
        if slot is None:  # the drive's SDO channel: the loop never uses it
            self.foreign += 1
            return False
        pending = self._pending
        if not msg.is_rx:
            self.marks_own = True
        elif self.marks_own or not pending[slot]:
            self.foreign += 1
            return False
        if pending[slot]:
            pending[slot] -= 1
        if slot == SLOT_SYNC:
            self.syncs_echoed += 1
        return True

    @property
    def newest_sync_echoed(self) -> bool:
        """The echo of the newest SYNC sent is in (the sample of this cycle may start)."""
        return self.syncs_echoed >= self.syncs_sent > 0

    def describe(self, msg: can.Message) -> str:
        """What a foreign frame ``msg`` is, for a stop message."""
        aid = msg.arbitration_id
        data = bytes(msg.data).hex() or "-"
        if aid == cia301.SYNC_ID:
            return f"a SYNC this controller did not send (data {data}): a second SYNC producer on the bus"
        if aid == self.rpdo_id:
            return (f"an RPDO1 frame (0x{aid:03X}, data {data}) this controller did not send: another node is "
                    f"commanding the drive")
        if aid == cia301.NMT_ID:
            return f"an NMT command this controller did not send (data {data}): another NMT master on the bus"
        return (f"SDO traffic on the drive's channel (0x{aid:03X}, data {data}) during control: another node is "
                f"talking to the drive")
