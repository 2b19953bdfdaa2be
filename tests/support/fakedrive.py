"""A tiny in-test CiA 402 drive from before the emulator existed; to be deleted once no test uses it.

New tests use the emulated drive (:class:`emulator.drive.DriveNode`, see :mod:`tests.support.drive`).
SDO and NMT come from a ``canopen.LocalNode`` on its own bus (the emulator's EDS as object dictionary); the
process data run in lockstep (:meth:`FakeDrive.process`) or in a thread / separate process (:meth:`FakeDrive.serve`).
The plant is a damped inertia driven by the applied torque (enough to close a loop around). Knobs inject the
failures the tests need.
Run as a script it serves on a python-can-remote URL: ``python -m tests.support.fakedrive ws://127.0.0.1:PORT/``.
"""

from __future__ import annotations

import math
import struct
import sys
import threading
from dataclasses import dataclass, field

import can
import canopen

from emulator.od import EDS_PATH
from flexrt.config import RunConfig
from flexrt.protocol import cia301, codec
from flexrt.protocol import cia402 as c
from tests.support.config import make_config

SW = {"SOD": 0x0250, "RTSO": 0x0231, "SO": 0x0233, "OE": 0x0237, "FAULT": 0x0208}


@dataclass
class Knobs:
    device_type: int = c.DEVICE_TYPE_402
    supported_modes: int = c.SUPPORTED_MODES_CST_BIT
    rated_torque_mNm: int = 1000
    bootup: bool = True
    respond: bool = True  # send TPDOs on SYNC
    fault_at_sync: int | None = None
    emcy_at_sync: int | None = None
    emcy_from_sync: int | None = None  # an EMCY after the TPDOs of every SYNC from this one on
    bad_dlc_at_sync: int | None = None
    stuck_state: str | None = None  # never leave this state
    heartbeat_every: int = 50  # SYNCs between heartbeats (lockstep)
    extra: dict = field(default_factory=dict)


class FakeDrive:
    def __init__(self, cfg: RunConfig, channel: str, interface: str = "virtual", knobs: Knobs | None = None) -> None:
        self.cfg = cfg
        self.k = knobs or Knobs()
        d = cfg.drive
        self.n = n = d.node_id
        values = {
            (cia301.OD_DEVICE_TYPE, 0): self.k.device_type, (c.OD_SUPPORTED_MODES, 0): self.k.supported_modes,
            (c.OD_RATED_TORQUE, 0): self.k.rated_torque_mNm, (cia301.OD_IDENTITY, 1): d.vendor_id,
            (cia301.OD_IDENTITY, 2): d.product_code, (c.OD_POSITION_ENCODER_RES, 1): d.motor_counts_per_rev,
            (c.OD_POSITION_ENCODER_RES, 2): 1, (c.OD_ADDITIONAL_ENCODER_INC, 0x01): d.link_counts_per_rev,
            (c.OD_MAX_TORQUE, 0): 1000, **self.k.extra,
        }
        od = canopen.import_od(str(EDS_PATH), n)
        for (index, sub), value in values.items():
            obj = od[index]
            var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]
            var.default = value
        self.node = canopen.LocalNode(n, od)
        self.node.add_read_callback(self._on_read)
        self.node._write_callbacks.remove(self.node.nmt.on_write)  # heartbeats come from on_sync only
        self.network = canopen.Network(can.Bus(interface=interface, channel=channel))
        self.network.NOTIFIER_CYCLE = 0.1
        self.network.add_node(self.node)
        self.network.subscribe(cia301.NMT_ID, self._on_nmt)
        self.network.connect()
        # no receive filters: on the virtual bus a filtered-out frame ends recv(0) early; handle() filters
        self.pdo_bus = can.Bus(interface=interface, channel=channel)
        self.nmt = cia301.HB_PRE_OPERATIONAL
        self.state = "SOD"
        self.rpdo = (0, 0)
        self.syncs = 0
        self.q = self.v = 0.0
        self.applied: list[tuple[int, int]] = []  # (controlword, torque raw) applied at each SYNC
        self.scaling_T = cfg.period
        self._stop = threading.Event()

    # ---------------------------------------------------------------- SDO / NMT
    def _on_read(self, index: int, subindex: int, od: object) -> int | None:
        if index == c.OD_MODES_DISPLAY:
            return struct.unpack("<b", self.node.data_store.get(c.OD_MODES, {}).get(0, b"\x00"))[0]
        return None

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        cmd, node = data[0], data[1]
        if node not in (0, self.n):
            return
        if cmd in (cia301.NMT_RESET_COMM, cia301.NMT_RESET_NODE):
            self.nmt = cia301.HB_PRE_OPERATIONAL
            self.state = "SOD"
            if self.k.bootup:
                self.network.send_message(cia301.HEARTBEAT_BASE + self.n, [cia301.HB_BOOTUP])
        elif cmd == cia301.NMT_START:
            self.nmt = cia301.HB_OPERATIONAL
        elif cmd == cia301.NMT_PRE_OPERATIONAL:
            self.nmt = cia301.HB_PRE_OPERATIONAL

    def written(self, index: int, sub: int) -> bytes | None:
        return self.node.data_store.get(index, {}).get(sub)

    # ---------------------------------------------------------------- process data
    def process(self, timeout: float = 0.0) -> int:
        """Handle every queued frame (SYNC -> apply RPDO, step plant, send TPDOs); returns frames handled."""
        count = 0
        while True:
            msg = self.pdo_bus.recv(timeout if count == 0 else 0.0)
            if msg is None:
                return count
            count += 1
            self.handle(msg)

    def handle(self, msg: can.Message) -> None:
        aid = msg.arbitration_id
        if aid == cia301.NMT_ID:
            return  # handled by the canopen network
        if aid == cia301.RPDO1_BASE + self.n and len(msg.data) == 4:
            self.rpdo = codec.RPDO1.unpack(msg.data)
        elif aid == cia301.SYNC_ID:
            self.on_sync()

    def on_sync(self) -> None:
        self.syncs += 1
        s = self.syncs
        if self.nmt != cia301.HB_OPERATIONAL:
            return
        cw, raw = self.rpdo
        self.applied.append((cw, raw))
        self._state_machine(cw)
        if self.k.fault_at_sync is not None and s >= self.k.fault_at_sync:
            self.state = "FAULT"
        tau = raw * self.k.rated_torque_mNm / 1e6 if self.state == "OE" else 0.0
        T = self.scaling_T
        for _ in range(10):  # damped inertia, J = 2e-3, b = 0.01
            a = (tau - 0.01 * self.v) / 2e-3
            self.v += a * T / 10
            self.q += self.v * T / 10
        n = self.n
        send = self.pdo_bus.send
        if self.k.emcy_at_sync is not None and s == self.k.emcy_at_sync:
            send(can.Message(arbitration_id=cia301.EMCY_BASE + n, is_extended_id=False,
                             data=codec.EMCY.pack(cia301.EMCY_ENCODER, 0x01, b"\0" * 5)))
        if s % self.k.heartbeat_every == 1:
            send(can.Message(arbitration_id=cia301.HEARTBEAT_BASE + n, data=[self.nmt], is_extended_id=False))
        if not self.k.respond:
            return
        counts = math.floor(self.q * self.cfg.drive.link_counts_per_rev / (2 * math.pi))
        sw = SW[self.state]
        tp1 = codec.TPDO1.pack(sw, raw if self.state == "OE" else 0, c.MODE_CST)
        if self.k.bad_dlc_at_sync is not None and s == self.k.bad_dlc_at_sync:
            tp1 = tp1[:4]
        send(can.Message(arbitration_id=cia301.TPDO1_BASE + n, data=tp1, is_extended_id=False))
        send(can.Message(arbitration_id=cia301.TPDO2_BASE + n, data=codec.TPDO2.pack(counts, 0), is_extended_id=False))
        send(can.Message(arbitration_id=cia301.TPDO3_BASE + n, data=codec.TPDO3.pack(counts), is_extended_id=False))
        if self.k.emcy_from_sync is not None and s >= self.k.emcy_from_sync:
            send(can.Message(arbitration_id=cia301.EMCY_BASE + n, is_extended_id=False,
                             data=codec.EMCY.pack(cia301.EMCY_ENCODER, 0x01, b"\0" * 5)))

    def _state_machine(self, cw: int) -> None:
        st = self.state
        if st == "FAULT" or (self.k.stuck_state is not None and st == self.k.stuck_state):
            return
        if not cw & 0x02:
            self.state = "SOD"
        elif cw & 0x0F == 0x06 and st in ("SOD", "SO", "OE"):
            self.state = "RTSO"
        elif cw & 0x0F == 0x07 and st in ("RTSO", "OE"):
            self.state = "SO"
        elif cw & 0x0F == 0x0F and st == "SO":
            self.state = "OE"

    # ---------------------------------------------------------------- threaded / process mode
    def serve(self) -> None:
        while not self._stop.is_set():
            msg = self.pdo_bus.recv(0.1)
            if msg is not None:
                self.handle(msg)

    def start_thread(self) -> threading.Thread:
        t = threading.Thread(target=self.serve, daemon=True)
        t.start()
        return t

    def close(self) -> None:
        self._stop.set()
        self.network.disconnect()
        self.pdo_bus.shutdown()


if __name__ == "__main__":  # a drive process on a python-can-remote bus
    url = sys.argv[1]
    rate = float(sys.argv[2]) if len(sys.argv) > 2 else 1000.0
    fake = FakeDrive(make_config(rate, drive={"pdo_layout": "standard"}), url, interface="remote")
    print("fake-drive: ready", flush=True)
    try:
        fake.serve()
    except KeyboardInterrupt:
        pass
    finally:
        fake.close()
