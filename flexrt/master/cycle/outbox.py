"""The control loop's transmit side: prebuilt frames reused every cycle, and the count of failed transmits.

Every frame the cycle sends is built once here (SYNC, RPDO1, NMT pre-operational, the master heartbeat); a cycle
only packs the RPDO1 payload in place (:data:`flexrt.protocol.codec.RPDO1`). Nothing is sent periodically by the
bus or a thread: the loop sends each SYNC itself, so a hung process stops the SYNCs and the drive's watchdog acts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import can

from flexrt.master.cycle.ownframes import OwnFrames
from flexrt.master.records import FLAG_OVERRUN, FLAG_SEND_FAILED
from flexrt.protocol import cia301, codec


class Outbox:
    """The frames of the cycle to drive ``node_id`` on ``bus``.

    ``master_heartbeat`` (master node id, period [s]) makes :meth:`heartbeat` send the master's heartbeat.
    ``own``: the echo accounting told of every SYNC, RPDO1 and NMT frame that went out. ``clock`` [s]: the loop's;
    :attr:`sync_before` / :attr:`sync_after` are its readings just before and after this cycle's SYNC was sent
    (NaN: none yet this cycle), ``sync_after`` the ``sync_send`` stamp of :mod:`~flexrt.master.cycle.stamps`.
    Per cycle :attr:`flags` collects ``FLAG_SEND_FAILED | FLAG_OVERRUN`` of a failed transmit;
    :attr:`consecutive_failures` counts the failed transmits since the last cycle without one (:meth:`begin`).
    """

    def __init__(self, bus: can.BusABC, node_id: int, master_heartbeat: tuple[int, float] | None = None,
                 own: OwnFrames | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.bus = bus
        self.clock = clock
        self.sync_before = self.sync_after = math.nan
        self.own = own or OwnFrames(node_id)
        self._sync = can.Message(arbitration_id=cia301.SYNC_ID, dlc=0, data=b"", is_extended_id=False)
        self._rpdo = can.Message(arbitration_id=cia301.RPDO1_BASE + node_id, data=bytearray(codec.RPDO1.size),
                                 is_extended_id=False)
        self._pack_rpdo = codec.RPDO1.pack_into
        self._nmt_preop = can.Message(arbitration_id=cia301.NMT_ID,
                                      data=codec.NMT.pack(cia301.NMT_PRE_OPERATIONAL, node_id), is_extended_id=False)
        self._heartbeat: can.Message | None = None
        self._heartbeat_period = 0.0
        self._next_heartbeat = -math.inf
        if master_heartbeat is not None:
            master_id, self._heartbeat_period = master_heartbeat
            self._heartbeat = can.Message(arbitration_id=cia301.HEARTBEAT_BASE + master_id,
                                          data=bytes([cia301.HB_OPERATIONAL]), is_extended_id=False)
        self.flags = 0
        self.send_failures = 0
        self.consecutive_failures = 0
        self.heartbeat_failures = 0

    def begin(self) -> None:
        """A new cycle: the previous one sent everything -> the consecutive count restarts."""
        if not self.flags & FLAG_SEND_FAILED:
            self.consecutive_failures = 0
        self.flags = 0
        self.sync_before = self.sync_after = math.nan

    def sync(self) -> can.CanError | None:
        """Send SYNC (DLC 0), stamped just before and after on the loop's clock; the transmit error if it failed."""
        self.sync_before = self.clock()
        error = self._send(self._sync)
        self.sync_after = self.clock()
        return error

    def rpdo(self, controlword: int, torque_raw: int) -> can.CanError | None:
        """Send RPDO1: controlword 0x6040, target torque 0x6071 [per-mille]; the transmit error if it failed."""
        self._pack_rpdo(self._rpdo.data, 0, controlword, torque_raw)
        return self._send(self._rpdo)

    def nmt_pre_operational(self) -> can.CanError | None:
        """Send NMT pre-operational to the drive (its PDOs end); the transmit error if it failed."""
        return self._send(self._nmt_preop)

    def heartbeat(self, now: float) -> None:
        """The master heartbeat, if one is due at ``now`` [s, loop clock]; never raises (the drive watches it)."""
        if self._heartbeat is None or now < self._next_heartbeat:
            return
        period = self._heartbeat_period
        # on the period grid, but never a burst after a stall
        self._next_heartbeat = max(self._next_heartbeat + period, now + 0.5 * period)
        try:
            self.bus.send(self._heartbeat)
        except Exception:  # noqa: BLE001 - a lost heartbeat is the drive watchdog's business
            self.heartbeat_failures += 1

    def _send(self, msg: can.Message) -> can.CanError | None:
        try:
            self.bus.send(msg)
        except can.CanError as e:
            self.send_failures += 1
            self.consecutive_failures += 1
            self.flags |= FLAG_SEND_FAILED | FLAG_OVERRUN
            return e
        self.own.sent(msg.arbitration_id)
        return None
