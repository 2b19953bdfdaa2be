"""The drive's receive queue with a look ahead: is a newer SYNC already waiting?

A real drive answers a SYNC within its own cycle, in hard real time. The emulator is a process that can be
preempted between taking a SYNC and sending its answer; if the master's next SYNC is on the bus by then, the answer
would land after it, where it passes for the next SYNC's. :meth:`Backlog.sync_waiting` reads whatever the bus has
queued (without handling it) just before the drive transmits; a SYNC among those frames means the answer is too
late and is dropped, as a real drive would have dropped it. :meth:`Backlog.recv` then hands the frames read ahead
out first, in order.
"""

from __future__ import annotations

from collections import deque

import can

from flexrt.protocol import cia301


class Backlog:
    """``bus`` with frames read ahead kept in order (at most ``limit``, more stay in the bus's own queue)."""

    def __init__(self, bus: can.BusABC, limit: int = 64) -> None:
        self.bus = bus
        self.limit = limit
        self._ahead: deque[can.Message] = deque()

    def recv(self, timeout: float | None) -> can.Message | None:
        """The next frame: one read ahead first, else the bus's (waiting up to ``timeout`` [s])."""
        if self._ahead:
            return self._ahead.popleft()
        return self.bus.recv(timeout)

    def sync_waiting(self) -> bool:
        """Read what the bus has queued now (kept for :meth:`recv`); True if a SYNC is among all frames read
        ahead."""
        ahead = self._ahead
        while len(ahead) < self.limit:
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            ahead.append(msg)
        return any(m.arbitration_id == cia301.SYNC_ID and not m.is_error_frame for m in ahead)
