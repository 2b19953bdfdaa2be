"""What SDO access to the drive's objects does: the checks and side effects of each write, and the values read.

canopen's ``LocalNode`` runs the SDO protocol and keeps the store (:mod:`emulator.od`); the node hands it each
request frame (:meth:`SdoEffects.on_request`, from the node's own receive loop) and it calls
:meth:`SdoEffects.on_read` and :meth:`SdoEffects.on_write` for every access. Before a write reaches here the
object, its sub-index, its access and the data length are checked (aborts 0x06020000, 0x06090011, 0x06010002,
0x06070010; reads of a write-only object 0x06010001). A write is then checked against the file's LowLimit /
HighLimit (0x06090032 below, 0x06090031 above), then by its handler (raising ``SdoAbortedError`` with the CiA 301
abort code refuses the download and nothing is stored: PDO parameters by :mod:`emulator.pdo_rules`), which
makes the node act on it; the value is stored afterwards. Objects without a handler are plain stored parameters
(0x1006, for one). Reads of process values (statusword, actual values, 0x1001, 0x603F, the link encoder, ...)
return the node's state; 0x2000 subs 1..5 of the emulator's own EDS return its counters. No SDO is served in
NMT Stopped.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import can
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from emulator import pdo_rules, startup
from emulator.nmt import NmtState
from emulator.od import (
    K_CONSUMER_HEARTBEAT,
    K_CONTROLWORD,
    K_MAX_TORQUE,
    K_MODES,
    K_TARGET_TORQUE,
    OD_DIAGNOSTICS,
    Key,
)
from flexrt.protocol import cia301, cia402, codec

if TYPE_CHECKING:
    from emulator.axis import TorqueStage
    from emulator.counters import DriveCounters
    from emulator.device import DeviceControl
    from emulator.nmt import HeartbeatConsumer, HeartbeatProducer, NmtSlave
    from emulator.od import DriveObjects
    from emulator.statemachine import StateMachine
    from emulator.syncclock import SyncClock
    from flexrt.config import RunConfig


class SdoNode(Protocol):
    """What the SDO server reaches of the drive node (:class:`emulator.drive.DriveNode` is one): its dictionary and
    process values, the objects whose writes act (device, torque stage, state machine, SYNC clock, heartbeats), its
    NMT state, its counters and the drive time ``now`` [s]."""

    cfg: RunConfig
    objs: DriveObjects
    pv: dict[Key, int]
    nmt: NmtSlave
    counters: DriveCounters
    device: DeviceControl
    torque: TorqueStage
    sm: StateMachine
    sync: SyncClock
    consumer: HeartbeatConsumer
    heartbeat: HeartbeatProducer
    now: float

    def rebuild_dispatch(self) -> None: ...

Handler = Callable[[int, int, int], None]  # (index, subindex, raw value); raises SdoAbortedError to refuse


def check_range(value: int, lo: int, hi: int) -> None:
    """Refuse ``value`` outside [lo, hi] with abort 0x06090030 (value range exceeded)."""
    if not lo <= value <= hi:
        raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)


class _SdoLink:
    """What canopen's ``SdoServer`` needs of a network: ``send_message`` (routed through the node)."""

    def __init__(self, send: Callable[[int, bytes], None]) -> None:
        self._send = send

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._send(can_id, bytes(data))


class SdoEffects:
    """The SDO server side of ``node``: its responses go out through ``send(cob_id, payload)``; the write
    handlers are keyed by object, (index, subindex) first, then index (every sub)."""

    def __init__(self, node: SdoNode, send: Callable[[int, bytes], None]) -> None:
        self._node = node
        node.objs.sdo.network = _SdoLink(send)
        node.objs.add_read_callback(self.on_read)
        node.objs.add_write_callback(self.on_write)
        self._by_key: dict[Key, Handler] = {
            K_CONTROLWORD: self._controlword,
            K_TARGET_TORQUE: self._target_torque,
            K_MODES: self._modes,
            K_MAX_TORQUE: self._max_torque,
            K_CONSUMER_HEARTBEAT: self._consumer_heartbeat,
        }
        d = node.cfg.drive
        if d.peak_current is not None and d.torque_scale == "rated_current":  # both set the peak current's cap
            for ref in (d.peak_current, d.rated_current):
                self._by_key[(ref.index, ref.sub)] = self._torque_cap
        self._by_index: dict[int, Handler] = {
            cia402.OD_TORQUE_SLOPE: self._torque_slope,
            cia402.OD_ABORT_CONNECTION: self._abort_connection,
            cia402.OD_QUICK_STOP_OPTION: self._quick_stop_option,
            cia301.OD_PRODUCER_HEARTBEAT: self._producer_heartbeat,
            cia402.OD_INTERPOLATION_PERIOD: self._interpolation_period,
        }

    # ------------------------------------------------------------------ frames and LocalNode callbacks

    def on_request(self, msg: can.Message, now: float) -> None:
        """An SDO request frame (8 bytes; others are counted as ignored)."""
        node = self._node
        if node.nmt.state is NmtState.STOPPED or len(msg.data) != 8:
            node.counters.ignored_frames += 1
            return
        node.counters.sdo_requests += 1
        node.objs.sdo.on_request(msg.arbitration_id, bytes(msg.data), msg.timestamp)

    def on_read(self, index: int, subindex: int, od: ODVariable) -> int | None:
        """The value of a process value or diagnostics object, or None (then the store answers)."""
        node = self._node
        value = node.pv.get((index, subindex))
        if value is not None:
            return value
        if index == OD_DIAGNOSTICS and subindex > 0 and node.objs.own:
            c = node.counters
            return (c.syncs, c.rpdos, c.malformed_rpdos, c.ignored_frames, c.emcys)[subindex - 1] & 0xFFFFFFFF
        return None

    def on_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        """Check and act on an SDO download of ``data`` (raw bytes of ``od``'s type)."""
        value = od.decode_raw(data)
        if od.min is not None and value < od.min:
            raise SdoAbortedError(cia301.ABORT_VALUE_LOW)
        if od.max is not None and value > od.max:
            raise SdoAbortedError(cia301.ABORT_VALUE_HIGH)
        if cia301.is_pdo_parameter(index):
            handler: Handler | None = self._pdo_parameter
        else:
            handler = self._by_key.get((index, subindex)) or self._by_index.get(index)
        if handler is not None:
            handler(index, subindex, value)

    # ------------------------------------------------------------------ handlers

    def _pdo_parameter(self, index: int, subindex: int, value: int) -> None:
        """0x1400../0x1600../0x1800../0x1A00..: :mod:`emulator.pdo_rules`, only in NMT Pre-operational (the
        layouts are read when the node enters Operational)."""
        node = self._node
        pdo_rules.check_write(node.objs, index, subindex, value, node.nmt.state is NmtState.PRE_OPERATIONAL)

    def _controlword(self, index: int, subindex: int, value: int) -> None:
        """0x6040 acts at once (not at the next SYNC, as over RPDO)."""
        self._node.pv[K_CONTROLWORD] = value
        self._node.device.controlword(value)

    def _target_torque(self, index: int, subindex: int, value: int) -> None:
        """0x6071 [per-mille]: latched at the next SYNC, as over RPDO."""
        self._node.pv[K_TARGET_TORQUE] = self._node.device.target_raw = value

    def _modes(self, index: int, subindex: int, value: int) -> None:
        """0x6060: only the drive's supported modes (:func:`emulator.startup.supported_modes`: CST only if the
        file's 0x6502 says so); 0x6061 follows at once."""
        if value not in self._node.device.supported_modes:
            raise SdoAbortedError(cia301.ABORT_VALUE_RANGE)
        self._node.device.set_mode(value)

    def _max_torque(self, index: int, subindex: int, value: int) -> None:
        """0x6072 [per-mille], at most INT16_MAX (the target it clamps is an INTEGER16)."""
        if value > codec.INT16_MAX:
            raise SdoAbortedError(cia301.ABORT_VALUE_HIGH)
        self._node.pv[K_MAX_TORQUE] = self._node.torque.max_permille = value

    def _torque_cap(self, index: int, subindex: int, value: int) -> None:
        """The peak current or the rated current [mA]: the torque cap is peak / rated from now on."""
        node = self._node
        node.torque.peak_permille = startup.peak_permille(node.cfg.drive, node.objs, {(index, subindex): value})

    def _torque_slope(self, index: int, subindex: int, value: int) -> None:
        """0x6087 [per-mille/s]: the quick-stop / fault-reaction ramp."""
        self._node.torque.slope_permille_s = value

    def _abort_connection(self, index: int, subindex: int, value: int) -> None:
        """0x6007: the reaction to a communication loss, 0..3."""
        check_range(value, 0, cia402.ABORT_OPTION_MAX)
        self._node.device.abort_option = value

    def _quick_stop_option(self, index: int, subindex: int, value: int) -> None:
        """0x605A: 0..8."""
        check_range(value, 0, cia402.QUICK_STOP_OPTION_MAX)
        self._node.sm.quick_stop_option = value

    def _interpolation_period(self, index: int, subindex: int, value: int) -> None:
        """0x60C2:01 value / :02 index: the drive's SYNC cycle is value x 10^index s from now on (a value of 0: the
        control period)."""
        node = self._node
        node.sync.follow(startup.interpolation_period(node.objs, {(index, subindex): value}))

    def _consumer_heartbeat(self, index: int, subindex: int, value: int) -> None:
        """0x1016:01: the watch on the master's heartbeat (node << 16 | ms); its COB-ID is received from now."""
        self._node.consumer.configure(value)
        self._node.rebuild_dispatch()

    def _producer_heartbeat(self, index: int, subindex: int, value: int) -> None:
        """0x1017 [ms]: the next heartbeat one new period from now."""
        self._node.heartbeat.configure(value, self._node.now)
