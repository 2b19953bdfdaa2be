"""A foreign node on the bench's bus: another master's frames, sent by a thread on a python-can Bus of its own.

:class:`ForeignNode` is what ``faults.*.foreign_node`` plays under ``flexrt faults``
(:mod:`flexrt.app.campaign.injector`): a second node that is not faked inside the controller but sends real frames on
the bus the bench runs on:

- ``rpdo1``: 0x200 + node id, controlword (u16) then target torque (i16, per-mille of rated), flexrt's RPDO1
  in both of its PDO layouts, at ``rate_hz`` for ``duration`` [s];
- ``sync``: 0x080 without data (a second SYNC producer), at ``rate_hz`` for ``duration``;
- ``nmt``: one NMT command ``nmt_command`` to the drive;
- ``sdo``: one SDO upload request of the statusword 0x6041 to the drive.

Frames go out on an absolute grid (no drift, no burst after a late wake-up: a missed slot is skipped). The
monotonic time of the first frame sent is :attr:`ForeignNode.first_sent`.
"""

from __future__ import annotations

import contextlib
import threading
import time

import can

from flexrt.config.faults import ForeignNode as ForeignSpec
from flexrt.protocol import cia301, cia402, codec

_SDO_UPLOAD_STATUSWORD = codec.SDO_REQUEST.pack(cia301.SDO_INITIATE_UPLOAD, cia402.OD_STATUSWORD, 0)


def frames_of(spec: ForeignSpec, node_id: int, rated_torque: float) -> tuple[can.Message, bool]:
    """The frame the node sends and whether it repeats (at ``spec.rate_hz``) or goes once."""
    if spec.frame == "rpdo1":
        raw = max(codec.INT16_MIN, min(codec.INT16_MAX, round(spec.torque * 1000.0 / rated_torque)))
        data, cob, repeat = codec.RPDO1.pack(spec.controlword & 0xFFFF, raw), cia301.RPDO1_BASE + node_id, True
    elif spec.frame == "sync":
        data, cob, repeat = b"", cia301.SYNC_ID, True
    elif spec.frame == "nmt":
        data, cob, repeat = codec.NMT.pack(spec.nmt_command & 0xFF, node_id), cia301.NMT_ID, False
    else:
        data, cob, repeat = _SDO_UPLOAD_STATUSWORD, cia301.SDO_RX_BASE + node_id, False
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False), repeat


class ForeignNode:
    """Sends ``spec``'s frames on ``bus`` from a daemon thread once :meth:`start` is called, then closes ``bus``;
    :meth:`stop` ends it early."""

    def __init__(self, spec: ForeignSpec, bus: can.BusABC, node_id: int, rated_torque: float) -> None:
        self.spec = spec
        self.bus = bus
        self.msg, self.repeat = frames_of(spec, node_id, rated_torque)
        self.first_sent: float | None = None  # [s, monotonic]
        self.sent = 0
        self.errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"foreign-{spec.frame}", daemon=True)

    @property
    def started(self) -> bool:
        return self._thread.ident is not None

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _send(self) -> None:
        try:
            self.bus.send(self.msg)
        except (can.CanError, OSError):
            self.errors += 1
            return
        if self.first_sent is None:
            self.first_sent = time.monotonic()
        self.sent += 1

    def _run(self) -> None:
        try:
            self._frames()
        finally:  # while the bench's bus still serves: a bus left open fails to close once its server is gone
            close_quietly(self.bus)

    def _frames(self) -> None:
        if not self.repeat:
            self._send()
            return
        step = 1.0 / self.spec.rate_hz
        start = time.monotonic()
        end = start + self.spec.duration
        i = 0
        while not self._stop.is_set():
            due = start + i * step
            now = time.monotonic()
            if due >= end:
                break
            if due > now:
                self._stop.wait(due - now)
                continue
            self._send()
            i = max(i + 1, int((time.monotonic() - start) / step))  # a missed slot is skipped, not caught up


def close_quietly(bus: can.BusABC | None) -> None:
    """Shut a python-can bus down, ignoring a server that is already gone."""
    if bus is not None:
        try:
            bus.shutdown()
        except Exception:  # python-can's remote client raises OSError and others here
            with contextlib.suppress(AttributeError):
                bus._is_shutdown = True  # type: ignore[attr-defined]  # not once more from its __del__
