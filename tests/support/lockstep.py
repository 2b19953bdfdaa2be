"""Lockstep of the control loop and a drive on python-can's virtual bus, with the injected :class:`FakeClock`.

:class:`LockstepBus` is the loop's bus (a :class:`can.BusABC`, the shape of python-can's ``VirtualBus``): every SYNC
it sends lets the drive handle its frames at once, and a receive that would wait moves the fake clock on by the
timeout instead of sleeping. :class:`FakeTimer` gives the loop its deadlines on the same clock.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import can

from flexrt.protocol import cia301, codec
from tests.support.clock import FakeClock


class LockstepBus(can.BusABC):
    """A virtual-bus node on ``channel`` whose time is ``clock``; ``on_sync()`` runs after each SYNC sent.

    ``fail_sends`` RPDO1 transmits (of node ``node_id``) fail with ENOBUFS, as a full SocketCAN queue does.
    The bus echoes the loop's own frames in bus order, marked (``is_rx`` False) as socketcan marks them, or, with
    ``marks_own=False``, unmarked as the embedded hub gives them. ``pre_sync()`` runs just before a SYNC goes on
    the bus (what another node sends then is ahead of the SYNC in bus order).
    """

    def __init__(self, channel: str, clock: FakeClock, on_sync: Callable[[], Any],
                 can_filters: list[dict[str, Any]] | None = None, node_id: int = 1, marks_own: bool = True,
                 pre_sync: Callable[[], Any] | None = None) -> None:
        self._bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)  # bus order
        self.clock = clock
        self.on_sync = on_sync
        self.pre_sync = pre_sync
        self.marks_own = marks_own
        self.stall_next = False  # the next SYNC's echo and answer reach the loop only after its deadline
        self._held: list[can.Message] = []  # frames the stall holds back (then read before anything else)
        self._late: Callable[[], Any] | None = None  # set while the stall lasts
        self.rpdo_id = cia301.RPDO1_BASE + node_id
        self.fail_sends = 0
        super().__init__(channel=channel, can_filters=can_filters)
        self.channel_info = f"lockstep {channel}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_sends and msg.arbitration_id == self.rpdo_id:
            self.fail_sends -= 1
            raise can.CanOperationError("Failed to transmit: No buffer space available [Error Code 105]")
        sync = msg.arbitration_id == cia301.SYNC_ID
        if self._late is not None:  # the loop's next frame (RPDO1, after its deadline): the stall ends, the
            self._late = None  # held echo and the drive's answer come before the next cycle
        if sync and self.pre_sync is not None:
            self.pre_sync()
        self._bus.send(msg)
        if sync:
            self.on_sync()  # the drive answers on time ...
        if sync and self.stall_next:  # ... but the bus (the hub) stalls: the echo, the answer and all before them
            self.stall_next = False  # reach the loop only after its deadline
            while (held := self._bus.recv(0.0)) is not None:
                self._held.append(held)
            self._late = self.on_sync

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._held and self._late is None:
            msg: can.Message | None = self._held.pop(0)
        else:
            msg = self._bus.recv(0.0) if not self._held else None
        if msg is not None and not self.marks_own:
            msg.is_rx = True
        return msg, False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame that passes the filters; none queued: the fake clock moves on by ``timeout``.

        Overrides ``BusABC.recv``, whose timeout runs on the real clock."""
        while True:
            msg, _ = self._recv_internal(0.0)
            if msg is None:
                if timeout:
                    self.clock.advance(timeout)
                return None
            if self._matches_filters(msg):
                return msg

    def shutdown(self) -> None:
        super().shutdown()
        self._bus.shutdown()


def lockstep_config(cfg: Any) -> Any:
    """``cfg`` as a lockstep run can honour it: ``sensing.timestamps: sync_echo`` (the default config's) becomes
    ``sync_send``. In lockstep the echo is on the bus the instant the SYNC is sent, but the virtual bus stamps it on
    the real clock, which the fake one knows nothing of: sync_echo read the test's own overhead, up to -1 ms and
    different on every run, as sampling offsets. The send stamp is the same instant here, on the fake clock."""
    if cfg.sensing.timestamps != "sync_echo":
        return cfg
    return dataclasses.replace(cfg, sensing=dataclasses.replace(cfg.sensing, timestamps="sync_send"))


class FakeTimer:
    """Deadlines t0 + n T on the fake clock; ``stalls`` maps a wait number to extra periods lost before it."""

    kind = "fake"

    def __init__(self, period: float, clock: FakeClock, stalls: dict[int, int] | None = None) -> None:
        self.period, self.clock, self.stalls = period, clock, stalls or {}
        self.n = -1
        self.waits = 0
        self.t0 = 0.0

    def start(self, t0: float | None = None) -> None:
        self.t0 = self.clock.now + self.period if t0 is None else t0
        self.n = -1

    def wait(self) -> int:
        self.waits += 1
        exp = 1 + self.stalls.get(self.waits, 0)
        self.n += exp
        self.clock.now = max(self.clock.now, self.deadline) + 2e-6  # wakes 2 us late
        return exp

    @property
    def deadline(self) -> float:
        return self.t0 + self.n * self.period

    def close(self) -> None:
        pass


def poller(drive: Any) -> Callable[[], None]:
    """``on_sync`` for an emulated :class:`~emulator.drive.DriveNode`: handle everything queued, now."""

    def process() -> None:
        while drive.poll(0.0):
            pass

    return process


def drain(bus: can.BusABC) -> list[can.Message]:
    """All frames already queued on a virtual bus."""
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)
    return out


def rpdos(frames: list[can.Message], node_id: int = 1) -> list[tuple[int, int]]:
    """(controlword, torque raw) of every RPDO1 among ``frames``."""
    return [codec.RPDO1.unpack(m.data) for m in frames if m.arbitration_id == cia301.RPDO1_BASE + node_id]


def assert_safe_end(frames: list[can.Message], node_id: int = 1) -> None:
    """Torque 0, then controlword 0x06 and 0x00 with torque 0, then NMT pre-operational, no SYNC after it."""
    cmds = rpdos(frames, node_id)
    assert cmds[-3][1] == 0 and cmds[-2] == (0x06, 0) and cmds[-1] == (0x00, 0)
    ids = [m.arbitration_id for m in frames]
    last_nmt = max(i for i, m in enumerate(frames) if m.arbitration_id == cia301.NMT_ID
                   and bytes(m.data) == bytes([cia301.NMT_PRE_OPERATIONAL, node_id]))
    assert cia301.SYNC_ID not in ids[last_nmt + 1:]
