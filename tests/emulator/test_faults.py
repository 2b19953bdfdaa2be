"""Drive-side fault injection (emulator.faultplayer) in lockstep: the drive on a virtual bus behind its FaultPlayer.

Each test enables the drive (plant clock ``sync``: control time advances one period per SYNC), runs cycles past
the fault's control time and checks what the drive really put on the bus against what it applied.
"""

from __future__ import annotations

import time
import uuid
from typing import Any

import can
import pytest

from emulator import od
from emulator.drive import DriveNode
from emulator.faultplayer import EMCY_OVERCURRENT_OUTPUT, K_TORQUE_ACTUAL, FaultPlayer
from flexrt.config import from_mapping
from flexrt.config.faults import Fault
from flexrt.errors import ConfigError
from flexrt.protocol import cia301, cia402, codec
from tests.support.clock import FakeClock
from tests.support.config import make_config
from tests.support.lockstep import drain

AT = 0.005  # [s] control time of the faults


class Rig:
    """A drive built on a FaultPlayer's bus, and a raw master stepping it by hand."""

    def __init__(self, *faults: dict[str, Any]) -> None:
        self.cfg = make_config(faults={"schedule": [{"at": AT, **f} for f in faults]})
        channel = f"faults-{uuid.uuid4().hex[:10]}"
        self.clock = FakeClock()
        self.lines: list[str] = []
        self.player = FaultPlayer(self.cfg.faults.drive_side(), can.Bus(interface="virtual", channel=channel),
                                  say=self.lines.append)
        self.drive = DriveNode(self.cfg, self.player.bus, clock=self.clock, clock_mode="sync")
        self.player.attach(self.drive)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.node_id = self.drive.node_id
        self.drive.start()
        self.step()
        self.send(cia301.NMT_ID, codec.NMT.pack(cia301.NMT_START, self.node_id))
        self.step()
        for cw in (cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON, cia402.CW_ENABLE_OPERATION):
            self.cycle(cw)

    def send(self, cob_id: int, data: bytes = b"") -> None:
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))

    def step(self) -> list[can.Message]:
        while self.player.poll(0.0):
            pass
        return drain(self.bus)

    def cycle(self, cw: int = cia402.CW_ENABLE_OPERATION, torque_raw: int = 200) -> list[can.Message]:
        self.clock.advance(self.drive.period)
        self.send(cia301.RPDO1_BASE + self.node_id, codec.RPDO1.pack(cw, torque_raw))
        self.send(cia301.SYNC_ID)
        return self.step()

    def values(self, frames: list[can.Message]) -> dict[od.Key, int]:
        """The mapped objects' raw values in the TPDOs among ``frames``."""
        out: dict[od.Key, int] = {}
        for lay in self.drive.pdos.tpdos:
            for m in frames:
                if lay.enabled and m.arbitration_id == lay.cob_id:
                    out.update(zip(lay.keys, lay.codec.unpack(bytes(m.data)), strict=True))
        return out

    def tpdo_ids(self) -> set[int]:
        return {lay.cob_id for lay in self.drive.pdos.tpdos if lay.enabled}

    def close(self) -> None:
        self.bus.shutdown()
        self.player.bus.shutdown()


@pytest.fixture
def rig_of() -> Any:
    rigs: list[Rig] = []

    def make(*faults: dict[str, Any]) -> Rig:
        rigs.append(Rig(*faults))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def test_torque_mismatch_reports_a_torque_actual_off_the_applied_torque(rig_of: Any) -> None:
    rig = rig_of({"torque_mismatch": {"offset": 0.3, "duration": 0.003}})
    reported = []
    for _ in range(12):
        v = rig.values(rig.cycle())
        reported.append((rig.drive.axis.t, v[K_TORQUE_ACTUAL], rig.drive.torque.applied))
    rated = rig.drive.scaling.rated_torque
    for t, raw, applied in reported:
        off = raw * rated / 1000.0 - applied
        inside = AT <= t < AT + 0.003
        assert off == pytest.approx(0.3 if inside else 0.0, abs=2e-3), (t, off)
    assert any("fault torque_mismatch began at" in s for s in rig.lines)


def test_encoder_glitch_is_one_sample_off(rig_of: Any) -> None:
    rig = rig_of({"encoder_glitch": {"counts": 2000}})
    link = rig.drive.link_key
    offs = []
    for _ in range(10):
        v = rig.values(rig.cycle())
        offs.append(v[link] - rig.drive.pv[link])
    assert sorted(offs) == [0] * 9 + [2000]


def test_encoder_stuck_holds_the_value(rig_of: Any) -> None:
    rig = rig_of({"encoder_stuck": {"duration": 0.004, "encoder": "motor"}})
    sent, true = [], []
    for _ in range(14):
        v = rig.values(rig.cycle(torque_raw=800))  # the motor moves
        sent.append(v[od.K_POSITION])
        true.append(rig.drive.pv[od.K_POSITION])
    held = [i for i, (s, t) in enumerate(zip(sent, true, strict=True)) if s != t]
    assert len(held) >= 3 and len({sent[i] for i in held}) == 1  # one value, held while the motor moved
    assert sent[-1] == true[-1]


def test_drop_and_duplicate_tpdo(rig_of: Any) -> None:
    drop = rig_of({"drop_tpdo": {"probability": 1.0, "duration": 0.003}})
    counts = [sum(m.arbitration_id in drop.tpdo_ids() for m in drop.cycle()) for _ in range(10)]
    per_sync = max(counts)
    assert per_sync > 0 and counts.count(0) == 3 and counts.count(per_sync) == 7
    dup = rig_of({"duplicate_tpdo": {"probability": 1.0, "duration": 0.003}})
    counts = [sum(m.arbitration_id in dup.tpdo_ids() for m in dup.cycle()) for _ in range(10)]
    assert counts.count(2 * per_sync) == 3 and counts.count(per_sync) == 7


def test_delay_tpdo_sends_them_later(rig_of: Any) -> None:
    rig = rig_of({"delay_tpdo": {"delay": 0.02, "probability": 1.0, "duration": 0.001}})
    now = [sum(m.arbitration_id in rig.tpdo_ids() for m in rig.cycle()) for _ in range(8)]
    assert now.count(0) == 1  # the SYNC inside the window: nothing at once
    time.sleep(0.03)
    rig.player.poll(0.0)
    late = [m for m in drain(rig.bus) if m.arbitration_id in rig.tpdo_ids()]
    assert len(late) == max(now)


def test_silence_sends_nothing_at_all(rig_of: Any) -> None:
    rig = rig_of({"silence": {"duration": 0.003}})
    counts = [len(rig.cycle()) for _ in range(10)]
    assert counts.count(0) == 3 and min(c for c in counts if c) > 0


def test_drive_fault_sends_its_emcy_and_faults(rig_of: Any) -> None:
    rig = rig_of({"drive_fault": {"code": "over_current"}})
    frames = [m for _ in range(10) for m in rig.cycle()]
    emcy = [m for m in frames if m.arbitration_id == cia301.EMCY_BASE + rig.node_id]
    assert emcy and int.from_bytes(emcy[0].data[:2], "little") == EMCY_OVERCURRENT_OUTPUT == 0x2310
    assert rig.drive.state in (cia402.DriveState.FAULT, cia402.DriveState.FAULT_REACTION_ACTIVE)


def test_stall_freezes_the_receive_loop(rig_of: Any) -> None:
    rig = rig_of({"stall": {"duration": 0.05}})
    took = []
    for _ in range(10):
        t = time.perf_counter()
        rig.cycle()
        took.append(time.perf_counter() - t)
    assert sum(d >= 0.05 for d in took) == 1


def test_a_fault_names_exactly_one_kind() -> None:
    with pytest.raises(ConfigError, match="exactly one kind"):
        Fault(at=1.0)
    with pytest.raises(ConfigError, match=r"faults.schedule\[0\].stall.durtion: unknown key"):
        from_mapping({"faults": {"schedule": [{"stall": {"durtion": 1}}]}})
    with pytest.raises(ConfigError, match=r"faults.schedule\[0\].stall.duration: must be in \(0, 10\] s"):
        make_config(faults={"schedule": [{"stall": {"duration": 20}}]})
    with pytest.raises(ConfigError, match=r"faults.campaign\[0\].faults\[0\].drop_tpdo.probability: must be in"):
        make_config(faults={"campaign": [{"name": "x", "faults": [{"drop_tpdo": {"probability": 1.5}}]}]})
