"""The emulated CiA 402 servo drive node: frames in, frames out, the plant stepped on SYNC.

:class:`DriveNode` is steppable and single-threaded: the caller passes every received frame to
:meth:`DriveNode.on_message` with the time ``now`` [s] of its clock and calls :meth:`DriveNode.tick` for the
timers (heartbeat, watchdogs); :meth:`DriveNode.poll` does both from the node's bus. SDO requests are served by
canopen's ``LocalNode`` called from here, so no thread of canopen's runs either.

On each SYNC k (see ``docs`` of the protocol and the plant timing):

    (a) advance the plant from SYNC k-1 to now under the torque held during that interval
        (``sync`` clock: whole periods ``cfg.period`` - one, unless the master skipped periods, see
        :class:`SyncGrid`; ``wall`` clock: the time elapsed),
    (b) sample the encoders,
    (c) apply the newest synchronous RPDO received since SYNC k-1 (controlword, then the target torque is
        latched: clamped to +-0x6072, quantised) - the torque acting from now on,
    (d) send the enabled TPDOs (as mapped) in order TPDO1, TPDO2, TPDO3, and record the row.

Brake: the plant stays at ``cfg.plant.initial_state`` until the first SYNC in Operation enabled while NMT
operational; that SYNC is plant time 0.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import can
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from emulator import pdo
from emulator.axis import Axis, TorqueStage
from emulator.nmt import HeartbeatConsumer, HeartbeatProducer, NmtAction, NmtSlave, NmtState
from emulator.od import DriveObjects, Key, startup_values
from emulator.record import Recorder
from emulator.statemachine import StateMachine
from emulator.syncgrid import SyncGrid
from flexrt.config import RunConfig
from flexrt.errors import ConfigError
from flexrt.model.build import drive_scaling, make_plant
from flexrt.protocol import cia301, cia402, codec

log = logging.getLogger(__name__)

# process values (index, subindex)
K_ERROR_REGISTER: Key = (cia301.OD_ERROR_REGISTER, 0)
K_ERROR_CODE: Key = (cia402.OD_ERROR_CODE, 0)
K_CONTROLWORD: Key = (cia402.OD_CONTROLWORD, 0)
K_STATUSWORD: Key = (cia402.OD_STATUSWORD, 0)
K_MODES: Key = (cia402.OD_MODES, 0)
K_MODES_DISPLAY: Key = (cia402.OD_MODES_DISPLAY, 0)
K_POSITION: Key = (cia402.OD_POSITION_ACTUAL, 0)
K_VELOCITY: Key = (cia402.OD_VELOCITY_ACTUAL, 0)
K_TARGET_TORQUE: Key = (cia402.OD_TARGET_TORQUE, 0)
K_MAX_TORQUE: Key = (cia402.OD_MAX_TORQUE, 0)
K_TORQUE_ACTUAL: Key = (cia402.OD_TORQUE_ACTUAL, 0)
K_LINK_POSITION: Key = (cia402.OD_ADDITIONAL_POSITION, 1)
OD_DIAGNOSTICS = 0x2000

SUPPORTED_MODES = (0, cia402.MODE_CST)
CATCH_UP_PERIODS = 3  # without SYNC for this long, tick() keeps the torque ramp (and a wall-clock plant) going
MAX_STEP = 1.0  # [s] longest single plant advance (a suspended process does not stall the node for minutes)

@dataclass
class DriveCounters:
    """Event counts of a run (also readable over SDO at 0x2000)."""

    syncs: int = 0
    rpdos: int = 0
    malformed_rpdos: int = 0
    ignored_frames: int = 0
    emcys: int = 0
    sdo_requests: int = 0
    watchdog_events: int = 0
    send_errors: int = 0
    internal_errors: int = 0


class _SdoLink:
    """What canopen's ``SdoServer`` needs of a network: ``send_message`` (routed through the node)."""

    def __init__(self, send: Callable[[int, bytes], None]) -> None:
        self._send = send

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._send(can_id, bytes(data))


class DriveNode:
    """The emulated drive on ``bus``.

    cfg: run configuration (``drive``, ``emulator``, ``plant``, ``disturbance``, ``rate_hz`` are used).
    clock: the time source [s] of :meth:`poll` (``time.monotonic`` in the process, a fake clock in tests).
    clock_mode: ``"sync"`` or ``"wall"`` (default ``cfg.emulator.clock``); node_id: default ``cfg.drive.node_id``.
    record: keep the per-SYNC record (:mod:`emulator.record`).
    """

    def __init__(self, cfg: RunConfig, bus: can.BusABC, *, clock: Callable[[], float] = time.monotonic,
                 clock_mode: str | None = None, node_id: int | None = None, record: bool = True) -> None:
        self.clock_mode = clock_mode or cfg.emulator.clock
        if self.clock_mode not in ("wall", "sync"):
            raise ConfigError(f"emulator.clock: must be 'wall' or 'sync', got {self.clock_mode!r}")
        self.node_id = cfg.drive.node_id if node_id is None else node_id
        if not 1 <= self.node_id <= 127:
            raise ConfigError(f"drive.node_id: must be in [1, 127], got {self.node_id}")
        self.cfg = cfg
        self.bus = bus
        self.clock = clock
        self.period = cfg.period
        self.wall_period = cfg.period * cfg.hil.time_scale  # SYNC spacing on the wall clock [s]
        self.timeout_periods = cfg.emulator.sync_timeout_periods
        self.scaling = drive_scaling(cfg)
        self.counters = DriveCounters()
        self.objs = DriveObjects(self.node_id, startup_values(cfg.drive))
        self.objs.sdo.network = _SdoLink(self._send)
        self.objs.add_read_callback(self._sdo_read)
        self.objs.add_write_callback(self._sdo_write)
        self.sm = StateMachine()
        self.nmt = NmtSlave(self.node_id)
        self.heartbeat = HeartbeatProducer()
        self.consumer = HeartbeatConsumer()
        self.axis = Axis(make_plant(cfg), self.scaling, cfg.plant.initial_state,
                         self.period if self.clock_mode == "sync" else None)
        self.torque = TorqueStage(self.scaling, cfg.drive.max_torque_permille, cfg.drive.torque_slope_permille_s)
        self.recorder = Recorder() if record else None
        self._pv: dict[Key, int] = {}
        self._handlers: dict[int, Callable[[can.Message, float], None]] = {}
        self._rpdos: list[pdo.PdoLayout] = []
        self._tpdos: list[pdo.PdoLayout] = []
        self._tpdo_count: list[int] = []
        self._tpdo_last: list[bytes | None] = []
        self._pdo_dirty = False
        self._abort_option = 3
        self._mode = cia402.MODE_CST
        self._target_raw = 0
        self._error_register = 0
        self._rx_pending: tuple[tuple[Key, ...], tuple[int, ...]] | None = None
        self._rpdo_seen = False
        self._rpdo_bad = False
        self._rpdo_alarm = False
        self._syncs_without_rpdo = 0
        self._sync_alarm = False
        self._encoder_fault = False
        self._now = 0.0
        self._last_update = 0.0  # drive time the plant / torque stage was last brought up to [s]
        self._t0: float | None = None  # drive time of the SYNC that released the brake [s] (wall clock)
        self._sync_seen_at = 0.0
        self._last_sync_ts: float | None = None
        self._grid = SyncGrid(self.wall_period, self.timeout_periods)
        self._load_parameters()
        self._rebuild_dispatch()

    # ------------------------------------------------------------------------------------------ public

    def start(self, now: float | None = None) -> None:
        """Power on: boot-up frame, Pre-operational, heartbeat producer started."""
        now = self.clock() if now is None else now
        self._now = self._last_update = self._sync_seen_at = now
        self._boot(now)

    @property
    def state(self) -> cia402.DriveState:
        """CiA 402 state."""
        return self.sm.state

    @property
    def statusword(self) -> int:
        return self._pv[K_STATUSWORD]

    @property
    def applied_torque(self) -> float:
        """Motor torque acting now [N m]."""
        return self.torque.applied

    @property
    def torque_enabled(self) -> bool:
        """The target torque is followed: Operation enabled, NMT operational, CST mode, encoders healthy."""
        return self.sm.enabled and self.nmt.operational and self._mode == cia402.MODE_CST and self.axis.healthy

    def poll(self, timeout: float | None, max_batch: int = 32) -> int:
        """Receive and handle up to ``max_batch`` frames (the first waits ``timeout`` [s]), then :meth:`tick`."""
        n = 0
        msg = self.bus.recv(timeout)
        while msg is not None:
            self.on_message(msg, self.clock())
            n += 1
            if n >= max_batch:
                break
            msg = self.bus.recv(0.0)
        self.tick(self.clock())
        return n

    def on_message(self, msg: can.Message, now: float) -> None:
        """Handle one received frame at drive time ``now`` [s]; unknown or malformed frames are counted."""
        self._now = now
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
        """Timers at drive time ``now`` [s]: heartbeat producer, heartbeat consumer, SYNC watchdog."""
        self._now = now
        if self.nmt.state is NmtState.INITIALISING:
            return
        if self.heartbeat.due(now):
            self._send(cia301.HEARTBEAT_BASE + self.node_id, codec.HEARTBEAT.pack(self.nmt.state.value))
        if self.consumer.expired(now):
            self._comm_loss(cia301.EMCY_HEARTBEAT_LOSS)
        silent = now - self._sync_seen_at
        if self.sm.enabled and not self._sync_alarm and silent > self.timeout_periods * self.wall_period:
            self._sync_alarm = True
            self._comm_loss(cia301.EMCY_RPDO_TIMEOUT)
        if now - self._last_update > CATCH_UP_PERIODS * self.wall_period:
            self._catch_up(now)

    def raise_fault(self, code: int = cia301.EMCY_CONTROL) -> None:
        """Internal fault: EMCY ``code``, Fault reaction active (torque ramp), then Fault."""
        self._emcy(code)
        self.sm.fault()
        self._settle(0.0)

    def shutdown(self) -> None:
        """Process exit: torque to zero at once, power stage off."""
        self.sm.disable_voltage()
        self.torque.off()
        self._settle(0.0)

    def meta(self) -> dict[str, Any]:
        """Scalars saved with the record."""
        return {"period": self.period, "clock": self.clock_mode, "node_id": self.node_id,
                **asdict(self.counters)}

    def save_record(self, path: str | Path) -> None:
        """Write the per-SYNC record to ``path`` (.npz)."""
        if self.recorder is not None:
            self.recorder.save(path, self.meta())

    # ------------------------------------------------------------------------------------------ NMT

    def _boot(self, now: float) -> None:
        self._send(cia301.HEARTBEAT_BASE + self.node_id, codec.HEARTBEAT.pack(cia301.HB_BOOTUP))
        self.nmt.boot()
        self.heartbeat.configure(self.objs.stored(cia301.OD_PRODUCER_HEARTBEAT), now)
        self.consumer.configure(self.objs.stored(cia301.OD_CONSUMER_HEARTBEAT, 1))
        self._load_pdos()
        self._rebuild_dispatch()

    def _on_nmt(self, msg: can.Message, now: float) -> None:
        if len(msg.data) != 2:
            self.counters.ignored_frames += 1
            return
        command, node = codec.NMT.unpack(msg.data)
        action = self.nmt.command(command, node)
        if action is NmtAction.ENTER_OPERATIONAL:
            self._load_pdos()
            self._rx_pending = None
            self._rpdo_seen = False
            self._syncs_without_rpdo = 0
        elif action is NmtAction.LEAVE_OPERATIONAL:
            self._rx_pending = None
            self.torque.off()
            self._settle(0.0)
        elif action in (NmtAction.RESET_NODE, NmtAction.RESET_COMMUNICATION):
            self._reset(now, application=action is NmtAction.RESET_NODE)
        self._rebuild_dispatch()

    def _reset(self, now: float, application: bool) -> None:
        """Reset node (application + communication) or reset communication, then boot-up."""
        self.objs.restore(cia301.ALL_AREAS if application else cia301.COMMUNICATION_AREA)
        if application:
            self.sm.power_on()
            self._target_raw = 0
        self._error_register = 0
        self._rx_pending = None
        self.torque.off()
        self._load_parameters()
        self._settle(0.0)
        self._boot(now)

    def _on_heartbeat(self, msg: can.Message, now: float) -> None:
        if len(msg.data) != 1:
            self.counters.ignored_frames += 1
            return
        self.consumer.heard(now)

    def _rebuild_dispatch(self) -> None:
        handlers: dict[int, Callable[[can.Message, float], None]] = {
            cia301.NMT_ID: self._on_nmt,
            cia301.SYNC_ID: self._on_sync,
            cia301.SDO_RX_BASE + self.node_id: self._on_sdo,
        }
        if self.consumer.cob_id is not None:
            handlers[self.consumer.cob_id] = self._on_heartbeat
        if self.nmt.operational:
            for layout in self._rpdos:
                if layout.enabled and layout.cob_id not in handlers:
                    handlers[layout.cob_id] = partial(self._on_rpdo, layout)
        self._handlers = handlers

    # ------------------------------------------------------------------------------------------ SDO

    def _on_sdo(self, msg: can.Message, now: float) -> None:
        if self.nmt.state is NmtState.STOPPED or len(msg.data) != 8:
            self.counters.ignored_frames += 1
            return
        self.counters.sdo_requests += 1
        self.objs.sdo.on_request(msg.arbitration_id, bytes(msg.data), msg.timestamp)
        if self._pdo_dirty and self.nmt.operational:
            self._load_pdos()
            self._rebuild_dispatch()

    def _sdo_read(self, index: int, subindex: int, od: ODVariable) -> int | None:
        value = self._pv.get((index, subindex))
        if value is not None:
            return value
        if index == OD_DIAGNOSTICS and subindex > 0:
            c = self.counters
            return (c.syncs, c.rpdos, c.malformed_rpdos, c.ignored_frames, c.emcys)[subindex - 1] & 0xFFFFFFFF
        return None

    def _sdo_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        """Checks and side effects of an SDO download (raise ``SdoAbortedError`` to refuse it)."""
        value = od.decode_raw(data)
        key = (index, subindex)
        if pdo.is_pdo_object(index):
            pdo.check_write(self.objs, index, subindex, value)
            self._pdo_dirty = True
        elif key == K_CONTROLWORD:
            self._pv[K_CONTROLWORD] = value
            self._apply_controlword(value)
        elif key == K_TARGET_TORQUE:
            self._pv[K_TARGET_TORQUE] = self._target_raw = value
        elif key == K_MODES:
            if value not in SUPPORTED_MODES:
                raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
            self._set_mode(value)
        elif key == K_MAX_TORQUE:
            if value > 32767:
                raise SdoAbortedError(cia301.ABORT_VALUE_HIGH)
            self._pv[K_MAX_TORQUE] = self.torque.max_permille = value
        elif index == cia402.OD_TORQUE_SLOPE:
            self.torque.slope_permille_s = value
        elif index == cia402.OD_ABORT_CONNECTION:
            if not 0 <= value <= cia402.ABORT_OPTION_MAX:
                raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
            self._abort_option = value
        elif index == cia402.OD_QUICK_STOP_OPTION:
            if not 0 <= value <= cia402.QUICK_STOP_OPTION_MAX:
                raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
            self.sm.quick_stop_option = value
        elif key == (cia301.OD_CONSUMER_HEARTBEAT, 1):
            self.consumer.configure(value)
            self._rebuild_dispatch()
        elif index == cia301.OD_PRODUCER_HEARTBEAT:
            self.heartbeat.configure(value, self._now)

    def _load_parameters(self) -> None:
        """Cache the drive parameters and seed the process values from the object store."""
        s = self.objs.stored
        self.torque.max_permille = s(cia402.OD_MAX_TORQUE)
        self.torque.slope_permille_s = s(cia402.OD_TORQUE_SLOPE)
        self._abort_option = s(cia402.OD_ABORT_CONNECTION)
        self.sm.quick_stop_option = s(cia402.OD_QUICK_STOP_OPTION)
        self._pv.update({
            K_ERROR_REGISTER: self._error_register,
            K_ERROR_CODE: 0,
            K_CONTROLWORD: s(cia402.OD_CONTROLWORD),
            K_TARGET_TORQUE: self._target_raw,
            K_MAX_TORQUE: self.torque.max_permille,
            K_TORQUE_ACTUAL: self.torque.applied_raw,
        })
        self._pv.setdefault(K_STATUSWORD, self.sm.statusword())
        link, motor, vel = self.axis.encoders()
        self._pv.update({K_POSITION: motor, K_VELOCITY: vel, K_LINK_POSITION: link})
        self._set_mode(s(cia402.OD_MODES))

    def _set_mode(self, mode: int) -> None:
        self._mode = mode
        self._pv[K_MODES] = self._pv[K_MODES_DISPLAY] = mode

    # ------------------------------------------------------------------------------------------ PDO

    def _load_pdos(self) -> None:
        """Read RPDO/TPDO communication and mapping parameters from the OD (defaults until the master maps)."""
        self._rpdos = pdo.read_rpdos(self.objs)
        self._tpdos = pdo.read_tpdos(self.objs)
        self._tpdo_count = [0] * len(self._tpdos)
        self._tpdo_last = [None] * len(self._tpdos)
        self._pdo_dirty = False

    def _on_rpdo(self, layout: pdo.PdoLayout, msg: can.Message, now: float) -> None:
        if len(msg.data) != layout.size:
            self.counters.malformed_rpdos += 1
            if not self._rpdo_bad:
                self._rpdo_bad = True
                self._emcy(cia301.EMCY_PDO_LENGTH)
            return
        self._rpdo_bad = False
        values = layout.codec.unpack(bytes(msg.data))
        self.counters.rpdos += 1
        self._rpdo_seen = True
        self._rpdo_alarm = False
        if layout.synchronous:
            self._rx_pending = (layout.keys, values)
        else:
            self._apply_rx(layout.keys, values)

    def _apply_rx(self, keys: tuple[Key, ...], values: tuple[int, ...]) -> None:
        """Received process data: target torque, mode and max torque first, then the controlword."""
        controlword = None
        for key, value in zip(keys, values, strict=True):
            if key == K_CONTROLWORD:
                controlword = value
            elif key == K_TARGET_TORQUE:
                self._target_raw = value
            elif key == K_MODES:
                if value not in SUPPORTED_MODES:
                    continue
                self._set_mode(value)
                continue
            elif key == K_MAX_TORQUE:
                value = min(value, 32767)
                self.torque.max_permille = value
            self._pv[key] = value
        if controlword is not None:
            self._apply_controlword(controlword)

    def _send_tpdos(self) -> None:
        pv = self._pv
        for i, layout in enumerate(self._tpdos):
            if not layout.enabled:
                continue
            t = layout.transmission_type
            payload = layout.codec.pack(*[pv[k] for k in layout.keys])
            if 1 <= t <= 240:
                self._tpdo_count[i] += 1
                if self._tpdo_count[i] < t:
                    continue
                self._tpdo_count[i] = 0
            elif payload == self._tpdo_last[i]:  # 0 (acyclic synchronous), 254/255: on change, checked at SYNC
                continue
            self._tpdo_last[i] = payload
            self._send(layout.cob_id, payload)

    def _rpdo_watch(self) -> None:
        """At each SYNC: count SYNCs without a valid RPDO; too many while enabled -> 0x8250 and 0x6007."""
        if self._rpdo_seen:
            self._syncs_without_rpdo = 0
        else:
            self._syncs_without_rpdo += 1
        self._rpdo_seen = False
        expected = any(layout.enabled for layout in self._rpdos)
        if (expected and self.sm.enabled and not self._rpdo_alarm
                and self._syncs_without_rpdo >= self.timeout_periods):
            self._rpdo_alarm = True
            self._comm_loss(cia301.EMCY_RPDO_TIMEOUT)

    # ------------------------------------------------------------------------------------------ SYNC

    def _sync_dt(self, msg: can.Message, now: float) -> float:
        """Plant step of this SYNC [s]: whole periods on the master's SYNC grid (sync clock) or the time since
        the last update (wall clock).

        Wall clock, once the brake is released: the plant is brought to this SYNC's time on the drive's clock
        measured from the releasing SYNC (absolute, so the plant's time never drifts from the controller's,
        whatever rounding or catch-up happened on the way). Before that: the local time since the last update.
        """
        if self.clock_mode == "sync":
            return self._grid.periods(now) * self.period
        if self.axis.released and self._t0 is not None:
            return min(max(now - self._t0 - self.axis.t, 0.0), MAX_STEP)
        local = now - self._last_update
        ts, prev = msg.timestamp, self._last_sync_ts
        self._last_sync_ts = ts if ts > 0.0 else None
        dt = local
        if prev is not None and ts > prev and abs((ts - prev) - local) < 0.25 * self.period:
            dt = ts - prev
        return min(max(dt, 0.0), MAX_STEP)

    def _latched_at(self, msg: can.Message, now: float) -> float:
        """When the SYNC reached the bus, on the drive clock: a drive latches its encoders on SYNC reception,
        not when its firmware gets to the frame. The frame's receive stamp (socketcan: the kernel's; loopback
        hub: the hub's; both on ``time.time()``) moved back by its age. Only on the process's real clock: an
        injected clock (lockstep tests) has no relation to the stamps, and keeps ``now``."""
        if self.clock is not time.monotonic:
            return now
        age = time.time() - msg.timestamp
        return now - age if 0.0 < age < 0.5 else now

    def _on_sync(self, msg: can.Message, now: float) -> None:
        if len(msg.data) > 1:
            self.counters.ignored_frames += 1
            return
        now = self._latched_at(msg, now)
        c = self.counters
        c.syncs += 1
        dt = self._sync_dt(msg, now)
        self._last_update = self._sync_seen_at = now
        self._sync_alarm = False
        # (a) physics over the past interval, (b) encoders
        self.axis.advance(dt, self.torque.applied)
        counts = self.axis.encoders()
        if not self.axis.healthy and not self._encoder_fault:
            self._encoder_fault = True
            self.raise_fault(cia301.EMCY_ENCODER)
        operational = self.nmt.operational
        # (c) synchronous process data, watchdog, brake, torque from now on
        if operational:
            rx = self._rx_pending
            if rx is not None:
                self._rx_pending = None
                self._apply_rx(*rx)
            self._rpdo_watch()
        if not self.axis.released and self.sm.enabled and operational:
            self.axis.release()
            self._t0 = now
        self._settle(dt, follow=True)
        pv = self._pv
        pv[K_LINK_POSITION], pv[K_POSITION], pv[K_VELOCITY] = counts
        # (d) transmit
        if operational:
            self._send_tpdos()
        if self.recorder is not None:
            self.recorder.append(c.syncs, now, self.axis.t if self.axis.released else math.nan, self.axis.x,
                                 self.torque.applied, pv[K_STATUSWORD], self.nmt.state.value, counts)

    def _catch_up(self, now: float) -> None:
        """No SYNC for a while: keep the torque ramp (and, on the wall clock, the plant) moving."""
        dt = min(now - self._last_update, MAX_STEP)
        self._last_update = now
        self._last_sync_ts = None
        if self.clock_mode == "wall":
            self.axis.advance(dt, self.torque.applied)
        self._settle(dt)

    # ------------------------------------------------------------------------------------------ drive

    def _apply_controlword(self, controlword: int) -> None:
        was_enabled = self.sm.enabled
        if self.sm.controlword(controlword):
            self._clear_errors()
        if self.sm.enabled and not was_enabled:
            self._sync_seen_at = self._now
            self._sync_alarm = self._rpdo_alarm = False
            self._syncs_without_rpdo = 0
        self._settle(0.0)

    def _settle(self, dt: float, follow: bool = False) -> None:
        """Bring the torque stage in line with the state (``follow``: latch the target, at SYNC) and the status."""
        sm = self.sm
        if sm.enabled:
            if not self.torque_enabled:
                self.torque.off()
            elif follow:
                self.torque.follow(self._target_raw)
        elif sm.stopping:
            if self.torque.ramp_down(dt):
                sm.stop_complete()
        else:
            self.torque.off()
        extra = ((cia402.SW_CST_TARGET_USED if self.torque_enabled else 0)
                 | (cia402.SW_INTERNAL_LIMIT if self.torque.limited else 0))
        self._pv[K_STATUSWORD] = sm.statusword(warning=self._error_register != 0, extra=extra)
        self._pv[K_TORQUE_ACTUAL] = self.torque.applied_raw

    def _comm_loss(self, code: int) -> None:
        """A watchdog fired: EMCY ``code`` and the 0x6007 abort-connection reaction."""
        self.counters.watchdog_events += 1
        self._emcy(code)
        self.sm.abort_connection(self._abort_option)
        self._settle(0.0)

    def _emcy(self, code: int) -> None:
        self._error_register |= cia301.error_register_bits(code)
        self._pv[K_ERROR_REGISTER] = self._error_register
        self._pv[K_ERROR_CODE] = code
        self._send_emcy(code)

    def _clear_errors(self) -> None:
        """Fault reset: error register and 0x603F cleared, EMCY 0x0000 (error reset) if anything was set."""
        if self._error_register or self._pv[K_ERROR_CODE]:
            self._error_register = 0
            self._pv[K_ERROR_REGISTER] = 0
            self._pv[K_ERROR_CODE] = 0
            self._send_emcy(cia301.EMCY_NO_ERROR)

    def _send_emcy(self, code: int) -> None:
        if self.nmt.state in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
            self.counters.emcys += 1
            self._send(cia301.EMCY_BASE + self.node_id, codec.EMCY.pack(code, self._error_register, bytes(5)))

    def _send(self, cob_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
        except (can.CanError, OSError):
            self.counters.send_errors += 1
