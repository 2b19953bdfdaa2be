"""The emulated drive in lockstep: a serving thread for SDO bring-up, a raw cycle master, the three-bus bench.

A lockstep test puts the drive and a master on ``virtual`` buses of one channel: the drive on its own bus, the
canopen ``RemoteNode`` (SDO, NMT) on a second, the raw cycle (SYNC, RPDO1, TPDO capture) on a third. While the
master's SDO client blocks, :class:`Serving` runs the drive's :meth:`~emulator.drive.DriveNode.poll` in a thread;
outside it the test steps the drive by hand with :class:`CycleMaster`. :class:`Downloads` records what a master
wrote to the drive over SDO.
"""

from __future__ import annotations

import threading
import uuid
from types import TracebackType
from typing import Any

import can
import canopen
from canopen.objectdictionary import ODVariable

from emulator.drive import DriveNode
from flexrt.config import RunConfig
from flexrt.protocol import cia301, cia402, codec
from tests.support.clock import FakeClock
from tests.support.config import make_config
from tests.support.lockstep import drain


class Serving:
    """Context manager: the drive polls its bus in a background thread (for blocking SDO/NMT master calls)."""

    def __init__(self, drive: DriveNode, timeout: float = 0.001) -> None:
        self.drive = drive
        self.timeout = timeout
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.drive.poll(self.timeout)

    def __enter__(self) -> Serving:
        self._thread.start()
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(5.0)


class Downloads:
    """The SDO downloads ``drive`` accepted (refused ones are not seen): (index, subindex) -> raw bytes, last one."""

    def __init__(self, drive: DriveNode) -> None:
        self.data: dict[tuple[int, int], bytes] = {}
        drive.objs.add_write_callback(self._on_write)  # called after the drive's own checks and effects

    def _on_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        self.data[(index, subindex)] = bytes(data)

    def u32(self, index: int, subindex: int) -> int:
        """The last value written to (index, subindex), as an unsigned integer (asserts it was written)."""
        data = self.data.get((index, subindex))
        assert data is not None, f"0x{index:04X}:{subindex} not written"
        return int.from_bytes(data, "little")


class CycleMaster:
    """The controller's cycle by hand: RPDO1 then SYNC, the drive stepped, its answers collected."""

    def __init__(self, drive: DriveNode, bus: can.BusABC, clock: FakeClock, node_id: int) -> None:
        self.drive = drive
        self.bus = bus
        self.clock = clock
        self.node_id = node_id

    def send(self, cob_id: int, data: bytes = b"") -> None:
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))

    def step(self) -> list[can.Message]:
        """Let the drive handle everything queued (at the current fake time); returns the drive's frames."""
        while self.drive.poll(0.0):
            pass
        return drain(self.bus)

    def nmt(self, command: int) -> list[can.Message]:
        self.send(cia301.NMT_ID, codec.NMT.pack(command, self.node_id))
        return self.step()

    def cycle(self, controlword: int | None = None, torque_raw: int = 0, sync: bool = True) -> list[can.Message]:
        """One period: advance the clock, optional RPDO1 (controlword, target torque), SYNC; returns the answers."""
        self.clock.advance(self.drive.period)
        if controlword is not None:
            self.send(cia301.RPDO1_BASE + self.node_id, codec.RPDO1.pack(controlword, torque_raw))
        if sync:
            self.send(cia301.SYNC_ID)
        return self.step()

    def tpdos(self, frames: list[can.Message]) -> dict[int, bytes]:
        """The TPDO payloads among ``frames`` keyed by COB-ID."""
        return {m.arbitration_id: bytes(m.data) for m in frames if 0x180 <= m.arbitration_id < 0x500}


class Bench:
    """Drive + canopen master (SDO/NMT) + raw cycle master on three virtual buses of a fresh channel.

    ``drive_options`` go to :class:`~emulator.drive.DriveNode` (``eds``, ``overrides``, ``bootup``, ``sdo``, ...).
    The canopen master's ``RemoteNode`` holds the dictionary of the file the drive plays.
    """

    def __init__(self, cfg: RunConfig | None = None, *, clock_mode: str | None = None, node_id: int | None = None,
                 canopen_master: bool = True, **drive_options: Any) -> None:
        self.cfg = cfg or make_config()
        self.channel = f"emu-{uuid.uuid4().hex[:10]}"
        self.clock = FakeClock()
        self.drive_bus = can.Bus(interface="virtual", channel=self.channel)
        self.cycle_bus = can.Bus(interface="virtual", channel=self.channel)
        self.drive = DriveNode(self.cfg, self.drive_bus, clock=self.clock, clock_mode=clock_mode, node_id=node_id,
                               **drive_options)
        self.node_id = self.drive.node_id
        self.master = CycleMaster(self.drive, self.cycle_bus, self.clock, self.node_id)
        self.network: canopen.Network | None = None
        self.node: canopen.RemoteNode | None = None
        if canopen_master:
            self.network = canopen.Network(can.Bus(interface="virtual", channel=self.channel))
            self.network.NOTIFIER_CYCLE = 0.02  # quick shutdown of its receive thread
            self.network.connect()
            self.node = self.network.add_node(self.node_id, str(self.drive.objs.eds_path))

    def start(self) -> list[can.Message]:
        """Power the drive on; returns its frames (the boot-up)."""
        self.drive.start()
        return self.master.step()

    def serving(self) -> Serving:
        return Serving(self.drive)

    def enable(self, torque_raw: int = 0) -> list[can.Message]:
        """NMT start, then shutdown / switch on / enable operation over RPDO1, one SYNC each."""
        self.master.nmt(cia301.NMT_START)
        frames: list[can.Message] = []
        for cw in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
            frames = self.master.cycle(cw, torque_raw)
        return frames

    def close(self) -> None:
        if self.network is not None:
            self.network.disconnect()
        self.drive_bus.shutdown()
        self.cycle_bus.shutdown()

    def __enter__(self) -> Bench:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
