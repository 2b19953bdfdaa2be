"""The lockstep rig: bring-up over SDO as ``flexrt run`` does, then the real control loop and the real emulated drive
stepped together on python-can's virtual bus, with an injected clock and timer; hooks on each SYNC inject faults."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import can
import numpy as np

from emulator.drive import DriveNode
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig, RunConfig
from flexrt.master.bringup.session import DriveSession, bringup_filters
from flexrt.master.cycle.loop import ControlLaw, ControlLoop, loop_filters
from flexrt.master.records import FLAG_STOPPING
from flexrt.model.build import drive_scaling
from flexrt.protocol import cia301
from tests.support.clock import FakeClock
from tests.support.config import make_config
from tests.support.drive import Serving
from tests.support.lockstep import FakeTimer, LockstepBus, drain, lockstep_config, poller
from tests.support.pd import PdStep

Hook = Callable[[int], object]  # called with the SYNC number (1 = the loop's first SYNC)


class Rig:
    """Bring-up over SDO as ``flexrt run`` does, then the loop and the drive in lockstep on a fresh channel.

    On each SYNC the loop sends, the ``before`` hooks run, then the drive handles its queued frames (unless
    :attr:`silent`; a SYNC number in :attr:`lost_syncs` never reaches it), then the ``after`` hooks. :attr:`node`
    is a second node on the bus (it keeps the timestamps it is given); :attr:`sniffer` sees every frame.
    """

    def __init__(self, cfg: RunConfig | None = None, *, duration: float = 0.1, step: ControlLaw | None = None,
                 can_filters: list[dict] | None = None, marks_own: bool = True, **loop_kw: object) -> None:
        self.cfg = cfg = lockstep_config(cfg or make_config())
        channel = f"lockstep-{uuid.uuid4().hex[:8]}"
        self.clock = FakeClock()
        self.drive_bus = can.Bus(interface="virtual", channel=channel)
        self.drive = DriveNode(cfg, self.drive_bus, clock=self.clock)
        self.sniffer = can.Bus(interface="virtual", channel=channel)
        self.node = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        filters = loop_filters(cfg.drive.node_id, cfg.drive.pdo_layout) if can_filters is None else can_filters
        self.pre: list[Hook] = []  # run just before a SYNC goes on the bus (with the number it will have)
        self.loop_bus = LockstepBus(channel, self.clock, self._on_sync, filters, marks_own=marks_own,
                                    pre_sync=lambda: [hook(self.syncs + 1) for hook in self.pre])
        self.session = DriveSession(cfg, open_bus(BusConfig("virtual", channel), bringup_filters(1)))
        self.drive.start()
        with Serving(self.drive):
            self.session.bring_up()
        poller(self.drive)()  # NMT start
        self.session.hand_over()  # the loop sends the master heartbeat from here, as in flexrt run
        self.before: list[Hook] = []
        self.after: list[Hook] = []
        self.silent = False
        self.lost_syncs: set[int] = set()
        self.syncs = 0
        self.step = step or PdStep(cfg)
        self.loop = ControlLoop(cfg, self.loop_bus, self.step, drive_scaling(cfg), duration=duration,
                                clock=self.clock, **loop_kw,  # type: ignore[arg-type]
                                master_heartbeat=(self.session.master_id, cfg.wall_ms(cfg.drive.heartbeat_ms) / 1000.0))
        self.timer = FakeTimer(cfg.period, self.clock)

    def _on_sync(self) -> None:
        self.syncs += 1
        n = self.syncs
        for hook in self.before:
            hook(n)
        if not self.silent:
            if n in self.lost_syncs:
                while (msg := self.drive_bus.recv(0.0)) is not None:
                    if msg.arbitration_id != cia301.SYNC_ID:
                        self.drive.on_message(msg, self.clock())
                self.drive.tick(self.clock())
            else:
                poller(self.drive)()
        for hook in self.after:
            hook(n)

    def send(self, cob_id: int, data: bytes, timestamp: float | None = None, **kw: object) -> None:
        """A frame from the second node (stamped now on the host clock, unless ``timestamp``)."""
        self.node.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False,
                                   timestamp=time.time() if timestamp is None else timestamp, **kw))

    def frames(self) -> list[can.Message]:
        return drain(self.sniffer)

    def control_rows(self) -> np.ndarray:
        rec = self.loop.records
        return np.flatnonzero(rec.k[: rec.n] >= 0)

    def stopped_row(self) -> int:
        """The row of the cycle in which the run stopped: the last one before the stop sequence's rows (three, or
        one after an intruder's stop)."""
        rec = self.loop.records
        steps = len(self.loop.stop_steps()) - self.loop.intruded  # the first step went with torque 0
        i = rec.n - steps - 1
        assert not rec.flags[i] & FLAG_STOPPING and (rec.flags[i + 1: rec.n] & FLAG_STOPPING).all()
        return i

    def close(self) -> None:
        self.session.close()
        self.loop_bus.shutdown()
        for bus in (self.drive_bus, self.sniffer, self.node):
            bus.shutdown()


def at(n: int, action: Callable[[], object]) -> Hook:
    return lambda sync: action() if sync == n else None


@dataclass
class LossRun:
    """How one rig run with unanswered SYNCs went (:func:`run_with_losses`)."""

    completed: bool
    reason: str  # the run's end, or the message of the safety stop that ended it
    missed: int
    skipped: int
    k: np.ndarray  # the rows' sample index (-1 before control)
    u: np.ndarray  # [N m] the rows' commands


def run_with_losses(cfg: RunConfig, step: ControlLaw, duration: float, lost: Iterable[int],
                    skipped: Mapping[int, int] | None = None) -> LossRun:
    """One rig run of ``duration`` [s] whose drive never answers the SYNCs numbered in ``lost`` (1 = the loop's
    first), and whose timer loses ``skipped[n]`` periods before its wait n: how it ended (a safety stop is an
    answer, not an error), its counts and its commands."""
    rig = Rig(cfg, duration=duration, step=step)
    rig.lost_syncs = set(lost)
    if skipped:
        rig.timer = FakeTimer(cfg.period, rig.clock, dict(skipped))
    try:
        try:
            result = rig.loop.run(rig.timer)
            completed, reason = result.completed, result.reason
        except Exception as e:  # noqa: BLE001 - the stop is the answer
            completed, reason = False, str(e)
        rec = rig.loop.records
        return LossRun(completed, reason, rig.loop.missed, rig.loop.skipped, rec.k[: rec.n].copy(),
                       rec.u[: rec.n].copy())
    finally:
        rig.close()


def bursts(share: float, mean: float, seed: int, end: int = 2100) -> set[int]:
    """SYNC numbers lost in bursts of geometric length (``mean`` samples), about ``share`` of them in all: a host
    whose hub or emulator falls behind for a while, then catches up."""
    rng = np.random.default_rng(seed)
    lost: set[int] = set()
    n = 1
    while n < end:
        if rng.random() < share / mean / (1.0 - share):
            length = int(rng.geometric(1.0 / mean))
            lost |= set(range(n, n + length))
            n += length
        n += 1
    return lost
