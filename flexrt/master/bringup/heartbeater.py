"""The master's heartbeat during bring-up: COB-ID 0x700 + master id, state operational, from a small thread.

The drive watches it (0x1016) from the moment bring-up arms its consumer; the control loop sends it itself once
bring-up hands over (raw frames, :class:`~flexrt.master.cycle.outbox.Outbox`).
"""

from __future__ import annotations

import threading

import can

from flexrt.protocol import cia301, codec

MASTER_NODE_ID = 0x7F  # the controller's own node id (its heartbeat is 0x700 + this)


def heartbeat_frame(master_id: int) -> can.Message:
    """One master heartbeat frame (state operational)."""
    return can.Message(arbitration_id=cia301.HEARTBEAT_BASE + master_id,
                       data=codec.HEARTBEAT.pack(cia301.HB_OPERATIONAL), is_extended_id=False)


class MasterHeartbeat:
    """The master's heartbeat every ``period`` [s] on ``bus`` from a daemon thread; :meth:`stop` ends it."""

    def __init__(self, bus: can.BusABC, master_id: int, period: float) -> None:
        self.period = period
        self.failures = 0
        self._bus = bus
        self._msg = heartbeat_frame(master_id)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flexrt-master-heartbeat", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._bus.send(self._msg)
            except Exception:  # noqa: BLE001 - a failing heartbeat is the drive's watchdog's business
                self.failures += 1
            self._stop.wait(self.period)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
