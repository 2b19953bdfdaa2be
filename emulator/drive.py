"""The emulated CiA 402 servo drive node: frames in, frames out, the plant stepped on SYNC.

:class:`DriveNode` is steppable, single-threaded: :meth:`~DriveNode.on_message` takes each frame with the time ``now``
[s] of its clock, :meth:`~DriveNode.tick` runs the timers, :meth:`~DriveNode.poll` does both from the node's bus.
SDO requests are served by canopen's ``LocalNode`` called from here, so no thread of canopen's runs either.

The node owns the bus I/O and composes its parts, each of one concept: object store and EDS/DCF (:mod:`emulator.od`;
the configuration's values in it, :mod:`emulator.startup`), SDO side (:mod:`emulator.sdo_effects`), NMT side
(:mod:`emulator.nmt_effects` over :mod:`emulator.nmt`), process data (:mod:`emulator.pdo_runtime`), plant clock
(:mod:`emulator.syncclock`), error reporting (:mod:`emulator.emcy`), CiA 402 device control and the torque gate
(:mod:`emulator.device`), plant and torque stage (:mod:`emulator.axis`).
On each SYNC k (the drive's side of the cycle, docs/design.md "On the bus"):

    (a) advance the plant from SYNC k-1 to now under the torque held during that interval (:class:`SyncClock`),
    (b) sample the encoders (and, when its file has 0x1013, stamp their latch on the drive clock [us]),
    (c) apply the newest synchronous RPDO received since SYNC k-1 (controlword, then the target torque is
        latched: clamped to +-0x6072, quantised) - the torque acting from now on,
    (d) send the enabled TPDOs in order TPDO1, TPDO2, TPDO3 (not for a SYNC got to too late), record the row.

The target torque acts only while :attr:`DriveNode.torque_enabled` (see :mod:`emulator.device`). Brake: the
plant stays at ``cfg.plant.initial_state`` until the first SYNC in Operation enabled while NMT operational; that
SYNC is plant time 0.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict
from functools import partial
from pathlib import Path
from typing import Any

import can

from emulator import od, pdo, startup
from emulator.axis import Axis, TorqueStage
from emulator.backlog import Backlog
from emulator.counters import DriveCounters
from emulator.device import DeviceControl
from emulator.emcy import EmcyProducer
from emulator.nmt import HeartbeatConsumer, HeartbeatProducer, NmtSlave, NmtState
from emulator.nmt_effects import NmtEffects
from emulator.pdo_runtime import PdoRuntime
from emulator.record import Recorder
from emulator.sdo_effects import SdoEffects
from emulator.syncclock import SyncClock
from flexrt.config import RunConfig
from flexrt.errors import ConfigError
from flexrt.model.build import drive_scaling, emulated_extra_delay, encoder_noise, make_plant
from flexrt.protocol import cia301, cia402

__all__ = ["DriveCounters", "DriveNode"]

log = logging.getLogger(__name__)


class DriveNode:
    """The emulated drive on ``bus``.

    cfg: run configuration (``drive``, ``emulator``, ``plant``, ``disturbance``, ``rate_hz``, ``hil.time_scale``).
    clock: the time source [s] of :meth:`poll` (``time.monotonic`` in the process, a fake clock in tests).
    clock_mode: ``"sync"`` or ``"wall"`` (default ``cfg.emulator.clock``); node_id: default ``cfg.drive.node_id``.
    eds: the EDS or DCF it plays (default ``cfg.drive.eds``, else the emulator's own): its objects, PDOs and
    defaults (:mod:`emulator.od`, :mod:`emulator.startup`). record: keep the per-SYNC record (:mod:`emulator.record`).

    Options that make it another drive (bring-up against a drive that differs from the configuration):
    overrides: ``{(index, subindex): raw value}`` start-up values written after those of ``cfg.drive``, restored
    on every NMT reset like them (e.g. ``{(0x1000, 0): 0x00020191}``, a CiA 401 device). The drive reports
    them over SDO; those it acts on (0x6072, 0x6087, 0x6007, 0x605A, 0x6060, 0x1016, 0x1017, PDO parameters)
    take effect, while the torque scale and encoder counts stay those of ``cfg.drive``. Objects the drive
    computes (statusword, actual values, the link object, 0x1001, 0x603F, 0x6061, 0x2000) raise
    ``ConfigError``, as do objects not in the file and values outside the object's type or limits.
    bootup: send the boot-up frame (0x700 + id, 0x00) at power-on and after NMT resets (False: it is lost).
    sdo: answer SDO requests (False: they are ignored and counted, as of a node whose SDO server is dead).

    Its parts are attributes (``objs``, ``nmt``, ``device`` with ``sm`` and ``torque``, ``pdos``, ``sync``, ``emcy``,
    ``axis``, ``recorder``, ``rx``); ``pv`` holds the process values (raw), ``counters`` the event counts.
    """

    def __init__(self, cfg: RunConfig, bus: can.BusABC, *, clock: Callable[[], float] = time.monotonic,
                 clock_mode: str | None = None, node_id: int | None = None, eds: str | Path | None = None,
                 record: bool = True, overrides: Mapping[od.Key, int] | None = None, bootup: bool = True,
                 sdo: bool = True) -> None:
        self.clock_mode = clock_mode or cfg.emulator.clock
        if self.clock_mode not in ("wall", "sync"):
            raise ConfigError(f"emulator.clock: must be 'wall' or 'sync', got {self.clock_mode!r}")
        self.node_id = cfg.drive.node_id if node_id is None else node_id
        if not 1 <= self.node_id <= 127:
            raise ConfigError(f"drive.node_id: must be in [1, 127], got {self.node_id}")
        self.cfg = cfg
        self.bus = bus
        self.rx = Backlog(bus)  # the receive queue, with a look ahead for a newer SYNC (emulator.backlog)
        self.clock = clock
        self.serves_sdo = sdo
        self.period, self.wall_period = cfg.period, cfg.period * cfg.hil.time_scale  # control period, its SYNC spacing
        self.scaling = drive_scaling(cfg)
        self.counters = DriveCounters()
        self.objs, self.link_key = startup.dictionary(cfg.drive, self.node_id, eds, overrides, cfg.period)  # link obj
        self.sdo_effects = SdoEffects(self, self._send)
        self.pv: dict[od.Key, int] = {}  # process values: the drive's state as SDO reads and TPDOs send it (raw)
        self.nmt = NmtSlave(self.node_id)
        self.heartbeat = HeartbeatProducer()
        self.consumer = HeartbeatConsumer()
        self.nmt_effects = NmtEffects(self, self._send, bootup)
        self.emcy = EmcyProducer(self.node_id, self.nmt, self.pv, self._send, self.counters)
        self.pdos = PdoRuntime(self.objs, self.pv, self._send, self.emcy, self.counters,
                               cfg.emulator.sync_timeout_periods)
        self.sync = SyncClock(self.clock_mode, self.period, self.wall_period, cfg.emulator.sync_timeout_periods,
                              stamped=clock is time.monotonic, reply_deadline=cfg.emulator.reply_deadline_fraction,
                              latch_delay=cfg.emulator.latch_delay)
        self.axis = Axis(make_plant(cfg), self.scaling, cfg.plant.initial_state,
                         self.period if self.clock_mode == "sync" else None, emulated_extra_delay(cfg),
                         encoder_noise(cfg))
        self.torque = TorqueStage(self.scaling, cfg.drive.max_torque_permille, cfg.drive.torque_slope_permille_s)
        self.device = DeviceControl(self.torque, self.nmt, self.axis, self.emcy, self.pv, self._on_enabled)
        self.sm = self.device.sm
        self.recorder = Recorder() if record else None
        self.now = 0.0  # drive time of the frame or tick being handled [s]
        self._handlers: dict[int, Callable[[can.Message, float], None]] = {}
        self._encoder_fault = False
        self.load_parameters()
        self.rebuild_dispatch()

    # ------------------------------------------------------------------------------------------ public

    def start(self, now: float | None = None) -> None:
        """Power on: boot-up frame, Pre-operational, heartbeat producer started."""
        now = self.clock() if now is None else now
        self.now = now
        self.sync.start(now)
        self.nmt_effects.boot(now)

    @property
    def state(self) -> cia402.DriveState:
        """CiA 402 state."""
        return self.sm.state

    @property
    def statusword(self) -> int:
        """0x6041 as the next TPDO1 sends it."""
        return self.pv[od.K_STATUSWORD]

    @property
    def applied_torque(self) -> float:
        """Motor torque acting now [N m]."""
        return self.torque.applied

    @property
    def torque_enabled(self) -> bool:
        """The target torque is followed: Operation enabled, NMT operational, CST mode, encoders healthy."""
        return self.device.torque_enabled

    def poll(self, timeout: float | None, max_batch: int = 32) -> int:
        """Receive and handle up to ``max_batch`` frames (the first waits up to ``timeout`` [s]), then :meth:`tick`."""
        n = 0
        msg = self.rx.recv(self.sync.wait(timeout, self.clock(), self.sm.enabled))
        while msg is not None:
            self.on_message(msg, self.clock())
            n += 1
            if n >= max_batch:
                break
            msg = self.rx.recv(0.0)
        self.tick(self.clock())
        return n

    def on_message(self, msg: can.Message, now: float) -> None:
        """Handle one received frame at drive time ``now`` [s]; unknown or malformed frames are counted."""
        self.now = now
        if self.nmt.state is NmtState.INITIALISING or msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            self.counters.ignored_frames += 1
            return
        handler = self._handlers.get(msg.arbitration_id)
        if handler is None:
            self.counters.ignored_frames += 1
            return
        try:
            handler(msg, now)
        except Exception:  # never let a frame take the drive down
            self.counters.internal_errors += 1
            log.exception("error handling frame 0x%03X", msg.arbitration_id)

    def tick(self, now: float) -> None:
        """Timers at drive time ``now`` [s]: heartbeat producer, heartbeat consumer, SYNC watchdog, catch-up."""
        self.now = now
        if self.nmt.state is NmtState.INITIALISING:
            return
        self.nmt_effects.beat(now)
        if self.consumer.expired(now):
            self._comm_loss(cia301.EMCY_HEARTBEAT_LOSS)
        if self.sync.silent(now, self.sm.enabled):
            self._comm_loss(cia301.EMCY_RPDO_TIMEOUT)
        dt = self.sync.catch_up(now)
        if dt is not None:  # no SYNC for a while: keep the torque ramp (and a wall-clock plant) moving
            if self.sync.plant_runs_between_syncs:
                self.axis.advance(dt, self.torque.applied)
            self.device.settle(dt)
        if self.recorder is not None:  # the drive's own reactions between SYNCs (watchdog ramp, faults)
            self.recorder.on_tick(self, now)

    def raise_fault(self, code: int = cia301.EMCY_CONTROL) -> None:
        """Internal fault: EMCY ``code``, Fault reaction active (torque ramp), then Fault."""
        self.device.fault(code)

    def shutdown(self) -> None:
        """Process exit: torque to zero at once, power stage off."""
        self.device.power_off()

    def meta(self) -> dict[str, Any]:
        """Scalars saved with the record."""
        return {"period": self.period, "clock": self.clock_mode, "node_id": self.node_id, **asdict(self.counters)}

    def save_record(self, path: str | Path) -> None:
        """Write the per-SYNC record to ``path`` (.npz)."""
        if self.recorder is not None:
            self.recorder.save(path, self.meta())

    # ------------------------------------------------------------------------------------------ for the parts

    def rebuild_dispatch(self) -> None:
        """The COB-IDs received in the present NMT state and configuration, and their handlers."""
        handlers: dict[int, Callable[[can.Message, float], None]] = {cia301.NMT_ID: self.nmt_effects.on_command,
                                                                     cia301.SYNC_ID: self._on_sync}
        if self.serves_sdo:
            handlers[cia301.SDO_RX_BASE + self.node_id] = self.sdo_effects.on_request
        if self.consumer.cob_id is not None:
            handlers[self.consumer.cob_id] = self.nmt_effects.on_heartbeat
        if self.nmt.operational:
            for layout in self.pdos.rpdos:
                if layout.enabled and layout.cob_id not in handlers:
                    handlers[layout.cob_id] = partial(self._on_rpdo, layout)
        self._handlers = handlers

    def _on_enabled(self) -> None:
        """Operation enabled: the SYNC and RPDO watchdogs count from now."""
        self.sync.rearm(self.now)
        self.pdos.rearm()

    def load_parameters(self) -> None:
        """Drive parameters from the object store; the process values seeded (power-on, NMT resets)."""
        self.sync.follow(startup.interpolation_period(self.objs))  # 0x60C2: the drive's SYNC cycle
        self.device.load(self.objs.param, startup.supported_modes(self.objs))
        self.torque.peak_permille = startup.peak_permille(self.cfg.drive, self.objs)
        link, motor, vel = self.axis.encoders()
        self.pv.update({od.K_POSITION: motor, od.K_VELOCITY: vel, self.link_key: link})  # link last: it may be 0x6064

    # ------------------------------------------------------------------------------------------ frames

    def _on_rpdo(self, layout: pdo.PdoLayout, msg: can.Message, now: float) -> None:
        rx = self.pdos.receive(layout, msg.data)
        if rx is not None:
            self.device.receive(*rx)

    def _on_sync(self, msg: can.Message, now: float) -> None:
        if len(msg.data) > 1:
            self.counters.ignored_frames += 1
            return
        now = self.sync.latched_at(msg.timestamp, now)
        self.counters.syncs += 1
        dt = self.sync.on_sync(msg.timestamp, now, self.axis)
        # (a) physics over the past interval, (b) encoders
        self.axis.advance(dt, self.torque.applied)
        counts = self.axis.encoders()
        if not self.axis.healthy and not self._encoder_fault:
            self._encoder_fault = True
            self.raise_fault(cia301.EMCY_ENCODER)
        operational = self.nmt.operational
        # (c) synchronous process data, watchdog, brake, torque from now on
        if operational:
            rx = self.pdos.take_pending()
            if rx is not None:
                self.device.receive(*rx)
            if self.pdos.watch(self.sm.enabled):
                self._comm_loss(cia301.EMCY_RPDO_TIMEOUT)
        if not self.axis.released and self.sm.enabled and operational:
            self.axis.release()
            self.sync.released(now)
        self.device.settle(dt, follow=True)
        pv = self.pv
        pv[od.K_POSITION], pv[od.K_VELOCITY], pv[self.link_key] = counts[1], counts[2], counts[0]  # link may be 0x6064
        pv[od.K_TIME_STAMP] = int(now * 1e6) & 0xFFFFFFFF  # the latch on the drive clock [us] (0x1013, if in its file)
        # (d) transmit: a real drive samples at SYNC in hard real time and never answers old SYNCs in a burst
        if operational and not self.sync.too_late(self.clock(), self.rx.sync_waiting(), self.counters):
            self.pdos.transmit()
        if self.recorder is not None:
            self.recorder.on_sync(self, now, counts)

    # ------------------------------------------------------------------------------------------ drive

    def _comm_loss(self, code: int) -> None:
        """A watchdog fired: EMCY ``code`` and the 0x6007 abort-connection reaction."""
        self.counters.watchdog_events += 1
        self.device.connection_lost(code)

    def _send(self, cob_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
        except (can.CanError, OSError):
            self.counters.send_errors += 1
