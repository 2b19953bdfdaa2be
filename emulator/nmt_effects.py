"""What NMT does to the drive node on the bus: boot-up, NMT commands and resets, heartbeat frames in and out.

The NMT state machine and the heartbeat timers are pure (:mod:`emulator.nmt`); this module turns frames into
their calls and their results into the node's reactions (CiA 301):

- boot-up: the boot-up frame (0x700 + id, 0x00; unless the node is built with ``bootup=False``), Pre-operational,
  heartbeat producer 0x1017 and consumer 0x1016:01 from the store (0: off, also where the file has no such
  object), PDO layouts read;
- start: PDO layouts re-read, the RPDO watchdog counts afresh; leaving Operational: torque off at once, a held
  RPDO dropped (the CiA 402 state is kept);
- reset communication: objects 0x1000..0x1FFF back to their start-up values, errors cleared, boot-up;
  reset node: all objects, and the CiA 402 state machine powered on again (Switch on disabled), then boot-up.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import can

from emulator.nmt import NmtAction
from flexrt.protocol import cia301, codec

if TYPE_CHECKING:
    from emulator.axis import TorqueStage
    from emulator.counters import DriveCounters
    from emulator.device import DeviceControl
    from emulator.emcy import EmcyProducer
    from emulator.nmt import HeartbeatConsumer, HeartbeatProducer, NmtSlave
    from emulator.od import DriveObjects
    from emulator.pdo_runtime import PdoRuntime


class NmtNode(Protocol):
    """What NMT reaches of the drive node (:class:`emulator.drive.DriveNode` is one): its id, NMT state and
    heartbeats, the dictionary it restores, the PDOs it starts and drops, and the device it powers on and off."""

    node_id: int
    nmt: NmtSlave
    heartbeat: HeartbeatProducer
    consumer: HeartbeatConsumer
    objs: DriveObjects
    pdos: PdoRuntime
    counters: DriveCounters
    device: DeviceControl
    emcy: EmcyProducer
    torque: TorqueStage

    def rebuild_dispatch(self) -> None: ...

    def load_parameters(self) -> None: ...


class NmtEffects:
    """The NMT side of ``node``; frames go out through ``send(cob_id, payload)``."""

    def __init__(self, node: NmtNode, send: Callable[[int, bytes], None], bootup: bool = True) -> None:
        self._node = node
        self._send = send
        self.bootup = bootup
        self.heartbeat_id = cia301.HEARTBEAT_BASE + node.node_id

    def boot(self, now: float) -> None:
        """Initialisation done at drive time ``now`` [s]: boot-up frame, Pre-operational."""
        node = self._node
        if self.bootup:
            self._send(self.heartbeat_id, codec.HEARTBEAT.pack(cia301.HB_BOOTUP))
        node.nmt.boot()
        node.heartbeat.configure(node.objs.param(cia301.OD_PRODUCER_HEARTBEAT) or 0, now)
        node.consumer.configure(node.objs.param(cia301.OD_CONSUMER_HEARTBEAT, 1) or 0)
        node.pdos.load()
        node.rebuild_dispatch()

    def beat(self, now: float) -> None:
        """Timer: the node's heartbeat frame (its NMT state) when one is due at ``now`` [s]."""
        node = self._node
        if node.heartbeat.due(now):
            self._send(self.heartbeat_id, codec.HEARTBEAT.pack(node.nmt.state.value))

    def on_command(self, msg: can.Message, now: float) -> None:
        """An NMT frame ``[command, node]`` (other lengths are counted as ignored)."""
        node = self._node
        if len(msg.data) != 2:
            node.counters.ignored_frames += 1
            return
        command, target = codec.NMT.unpack(msg.data)
        action = node.nmt.command(command, target)
        if action is NmtAction.ENTER_OPERATIONAL:
            node.pdos.enter_operational()
        elif action is NmtAction.LEAVE_OPERATIONAL:
            node.pdos.drop_pending()
            node.device.torque_off()
        elif action in (NmtAction.RESET_NODE, NmtAction.RESET_COMMUNICATION):
            self._reset(now, application=action is NmtAction.RESET_NODE)
        node.rebuild_dispatch()

    def on_heartbeat(self, msg: can.Message, now: float) -> None:
        """A heartbeat of the watched producer (the master; other lengths than 1 are counted as ignored)."""
        if len(msg.data) != 1:
            self._node.counters.ignored_frames += 1
            return
        self._node.consumer.heard(now)

    def _reset(self, now: float, application: bool) -> None:
        """Reset node (application + communication) or reset communication, then boot-up."""
        node = self._node
        node.objs.restore(cia301.ALL_AREAS if application else cia301.COMMUNICATION_AREA)
        if application:
            node.device.power_on()
        node.emcy.forget()
        node.pdos.drop_pending()
        node.torque.off()
        node.load_parameters()
        node.device.settle(0.0)
        self.boot(now)
