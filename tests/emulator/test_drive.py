"""The drive node in lockstep: torque gating, plant timing and brake, watchdogs, bad frames, record."""

from __future__ import annotations

import math
import random

import can
import numpy as np
import pytest

from emulator.syncgrid import SyncGrid
from flexrt.model.build import drive_scaling, make_plant
from flexrt.protocol import cia301, cia402, codec
from tests.support.config import make_config
from tests.support.drive import Bench

S = cia402.DriveState
OE = cia402.CW_ENABLE_OPERATION


def tpdo1(frames: list[can.Message], node_id: int = 1) -> tuple[int, int, int]:
    (msg,) = [m for m in frames if m.arbitration_id == 0x180 + node_id]
    return codec.TPDO1.unpack(msg.data)


def emcys(frames: list[can.Message], node_id: int = 1) -> list[tuple[int, int]]:
    return [codec.EMCY.unpack(m.data)[:2] for m in frames if m.arbitration_id == 0x80 + node_id]


def test_torque_applied_only_in_operation_enabled_and_nmt_operational() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.master.nmt(cia301.NMT_START)
        for cw in (0, cia402.CW_SHUTDOWN, cia402.CW_SWITCH_ON):
            sw, tq, _ = tpdo1(b.master.cycle(cw, 300))
            assert tq == 0 and b.drive.applied_torque == 0.0
        sw, tq, _ = tpdo1(b.master.cycle(OE, 300))
        assert cia402.decode_state(sw) is S.OPERATION_ENABLED and tq == 300
        assert b.drive.applied_torque == pytest.approx(0.3)
        b.master.nmt(cia301.NMT_PRE_OPERATIONAL)
        assert b.drive.applied_torque == 0.0
        assert b.master.cycle(OE, 300) == []  # no PDOs, RPDO not processed
        assert b.drive.applied_torque == 0.0 and b.drive.state is S.OPERATION_ENABLED
        b.master.nmt(cia301.NMT_START)
        b.master.cycle(OE, 250)
        assert b.drive.torque.applied_raw == 250
        sw, tq, _ = tpdo1(b.master.cycle(cia402.CW_SWITCH_ON, 250))  # disable operation
        assert cia402.decode_state(sw) is S.SWITCHED_ON and tq == 0


def test_torque_gate_is_the_state_machines_enable_not_the_target() -> None:
    """Every RPDO1 carries a non-zero target torque. Outside Operation enabled the drive applies none: torque actual
    0x6077, statusword bit 12 (target torque used) and the torque acting on the plant stay zero, and the brake
    holds. After a quick stop or a fault the torque ramps down by 0x6087 to zero and stays there, target or not."""
    x0 = (0.3, 0.0, 0.3, 0.0)
    cfg = make_config(plant={"initial_state": list(x0)}, drive={"torque_slope_permille_s": 100000})  # 100 / period
    target = 400

    with Bench(cfg, canopen_master=False) as b:
        drive = b.drive

        def cycle(controlword: int) -> tuple[S, int, int]:
            sw, tq, _ = tpdo1(b.master.cycle(controlword, target))
            assert tq == drive.objs.value(cia402.OD_TORQUE_ACTUAL) == drive.torque.applied_raw
            assert bool(sw & cia402.SW_CST_TARGET_USED) == drive.torque_enabled
            return cia402.decode_state(sw), tq, sw

        def held_off(controlword: int, state: S, n: int = 5) -> None:
            for _ in range(n):
                got, tq, sw = cycle(controlword)
                assert got is state and tq == 0 and drive.applied_torque == 0.0
                assert not drive.torque_enabled and not sw & cia402.SW_CST_TARGET_USED

        def ramp(controlword: int) -> list[int]:
            torques = []
            for _ in range(20):
                state, tq, _ = cycle(controlword)
                torques.append(tq)
                if state not in (S.QUICK_STOP_ACTIVE, S.FAULT_REACTION_ACTIVE):
                    break
            assert torques[:3] == [300, 200, 100] and torques[-1] == 0
            assert all(a > c for a, c in zip(torques, torques[1:], strict=False) if a)  # down, never back up
            return torques

        b.start()
        b.master.nmt(cia301.NMT_START)
        held_off(0, S.SWITCH_ON_DISABLED)
        held_off(cia402.CW_SHUTDOWN, S.READY_TO_SWITCH_ON)
        held_off(cia402.CW_SWITCH_ON, S.SWITCHED_ON)
        assert drive.axis.x == x0 and not drive.axis.released  # no torque reached the plant, the brake holds
        state, tq, sw = cycle(OE)
        assert state is S.OPERATION_ENABLED and tq == target and sw & cia402.SW_CST_TARGET_USED
        held_off(cia402.CW_SWITCH_ON, S.SWITCHED_ON)  # disable operation: zero at once, target still sent
        held_off(cia402.CW_SHUTDOWN, S.READY_TO_SWITCH_ON)
        held_off(cia402.CW_SWITCH_ON, S.SWITCHED_ON)

        assert cycle(OE)[1] == target
        ramp(cia402.CW_QUICK_STOP)  # quick stop, 0x605A = 2: ramp, then Switch on disabled
        held_off(cia402.CW_QUICK_STOP, S.SWITCH_ON_DISABLED)
        held_off(cia402.CW_SHUTDOWN, S.READY_TO_SWITCH_ON)
        held_off(cia402.CW_SWITCH_ON, S.SWITCHED_ON)

        assert cycle(OE)[1] == target
        drive.raise_fault(cia301.EMCY_OVERCURRENT)
        ramp(OE)  # the master keeps commanding enable operation and the target
        held_off(OE, S.FAULT, n=10)
        # the plant saw torque only in Operation enabled and on the ramps to zero
        rec = drive.recorder.arrays()
        acting = {S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE, S.FAULT_REACTION_ACTIVE}
        states = [cia402.decode_state(int(sw)) for sw in rec["statusword"]]
        assert all(tau == 0.0 for tau, state in zip(rec["tau"], states, strict=True) if state not in acting)
        assert {state for tau, state in zip(rec["tau"], states, strict=True) if tau != 0.0} == acting


def test_target_torque_clamped_to_max_torque() -> None:
    with Bench() as b:
        b.start()
        with b.serving():
            b.node.sdo[0x6072].raw = 400
        b.master.step()
        b.enable()
        sw, tq, _ = tpdo1(b.master.cycle(OE, 900))
        assert tq == 400 and sw & (1 << 11)  # internal limit active
        assert b.drive.applied_torque == pytest.approx(drive_scaling(b.cfg).torque_si(400))
        sw, tq, _ = tpdo1(b.master.cycle(OE, -32768))
        assert tq == -400
        sw, tq, _ = tpdo1(b.master.cycle(OE, -399))
        assert tq == -399 and not sw & (1 << 11)


def test_brake_holds_plant_until_operation_enabled() -> None:
    x0 = (0.4, 0.0, 0.4, 0.0)  # gravity would swing it down at once
    cfg = make_config(plant={"initial_state": list(x0)})
    with Bench(cfg, canopen_master=False) as b:
        b.start()
        b.master.nmt(cia301.NMT_START)
        for _ in range(5):
            b.master.cycle(0, 500)
        b.master.cycle(cia402.CW_SHUTDOWN, 500)
        b.master.cycle(cia402.CW_SWITCH_ON, 500)
        assert b.drive.axis.x == x0 and not b.drive.axis.released
        b.master.cycle(OE, 0)  # release: plant time 0 at this SYNC
        assert b.drive.axis.released and b.drive.axis.x == x0
        b.master.cycle(OE, 0)
        assert b.drive.axis.x != x0
        b.master.cycle(0, 0)  # power off: the arm keeps moving (no brake again)
        x = b.drive.axis.x
        b.master.cycle(0, 0)
        assert b.drive.axis.x != x
        rec = b.drive.recorder.arrays()
        released = ~np.isnan(rec["t"])
        assert released.tolist() == [False] * 7 + [True] * 4
        assert np.all(rec["x"][:8] == x0)
        assert rec["t"][7:].tolist() == [k * b.drive.period for k in range(4)]


def run_sequence(cfg_seed: int = 0) -> tuple[Bench, list[int], list[list[can.Message]]]:
    cfg = make_config(disturbance={"kind": "sine", "amplitude": 0.05, "omega": 20.0},
                       plant={"initial_state": [0.1, 0.0, 0.05, 0.0]})
    b = Bench(cfg, canopen_master=False)
    b.start()
    b.enable(torque_raw=0)
    rng = random.Random(cfg_seed)
    us = [rng.randint(-400, 400) for _ in range(150)]
    frames = [b.master.cycle(OE, u) for u in us]
    return b, us, frames


def test_sync_clock_timing_equals_offline_plant_sample_for_sample() -> None:
    b, us, frames = run_sequence()
    try:
        cfg = b.cfg
        T = cfg.period
        rec = b.drive.recorder.arrays()
        i0 = int(np.flatnonzero(~np.isnan(rec["t"]))[0])
        plant, s = make_plant(cfg), drive_scaling(cfg)
        # offline: sample k at t_k = k T; the torque sent after sample k acts on [t_{k+1}, t_{k+2})
        x = tuple(cfg.plant.initial_state)
        applied = [0.0] + [s.torque_si(u) for u in us]  # the enable cycle sent 0
        for k in range(len(us) + 1):
            if k > 0:
                x = plant.advance(x, (k - 1) * T, applied[k - 1], T)
            row = i0 + k
            assert rec["t"][row] == k * T
            assert tuple(rec["x"][row]) == x  # bit-exact
            assert rec["tau"][row] == applied[k]
            if k > 0:
                link_frame = frames[k - 1][2]
                assert link_frame.arbitration_id == 0x381
                assert codec.TPDO3.unpack(link_frame.data)[0] == math.floor(s.link_counts(x[0]))
                assert codec.TPDO1.unpack(frames[k - 1][0].data)[1] == us[k - 1]
    finally:
        b.close()


def test_sync_clock_runs_are_deterministic() -> None:
    a, _, fa = run_sequence(1)
    b, _, fb = run_sequence(1)
    try:
        ra, rb = a.drive.recorder.arrays(), b.drive.recorder.arrays()
        for key in ra:
            assert np.array_equal(ra[key], rb[key], equal_nan=key in ("t", "x", "tau", "wall")), key
        assert [[bytes(m.data) for m in f] for f in fa] == [[bytes(m.data) for m in f] for f in fb]
    finally:
        a.close()
        b.close()


def test_wall_clock_advances_by_elapsed_time() -> None:
    with Bench(clock_mode="wall", canopen_master=False) as b:
        b.start()
        b.enable()
        T = b.drive.period
        for gap in (1, 1, 2, 1):
            b.clock.advance((gap - 1) * T)
            b.master.cycle(OE, 100)
        t = b.drive.recorder.arrays()["t"]
        assert np.allclose(np.diff(t[-5:]), [T, T, 2 * T, T], rtol=0, atol=1e-12)


def test_sync_clock_advances_by_the_periods_the_master_skipped() -> None:
    """A master that overran skips periods without SYNC; on the sync clock the plant still moves on by the periods
    that passed on the master's grid (not one per SYNC), so it stays on the controller's time."""
    with Bench(clock_mode="sync", canopen_master=False) as b:
        b.start()
        b.enable()
        T = b.drive.period
        for gap in (1, 1, 2, 1, 4, 1):
            b.clock.advance((gap - 1) * T)
            b.master.cycle(OE, 100)
        t = b.drive.recorder.arrays()["t"]
        assert list(np.round(np.diff(t[-7:]) / T, 9)) == [1, 1, 2, 1, 4, 1]
        assert t[-1] == round(t[-1] / T) * T  # whole periods, computed as the offline simulation indexes them


def test_sync_grid_counts_skipped_periods_not_lateness() -> None:
    wp = 0.040  # a 1 ms period at time scale 40
    g = SyncGrid(wp, restart_periods=20)
    t0 = 100.0
    late = [0.002, 0.0, 0.030, 0.001, 0.038, 0.0005]  # wake-up lateness below one period: no skip
    assert [g.periods(t0 + j * wp + lat) for j, lat in enumerate(late)] == [1] * 6
    # the first SYNC was 2 ms late, so the envelope had to come down; a SYNC later than all the others is still
    # its own period, and one skipped period (no SYNC for j = 6) counts two
    assert g.periods(t0 + 7 * wp + 0.003) == 2
    assert g.periods(t0 + 8 * wp) == 1
    assert g.periods(t0 + 12 * wp + 0.039) == 4  # three skipped, the next SYNC late by almost a period
    assert g.periods(t0 + 13 * wp) == 1
    # the stream stopped for longer than the SYNC watchdog: a new grid, at a new phase
    assert g.periods(t0 + 60 * wp + 0.017) == 1
    assert [g.periods(t0 + j * wp + 0.017) for j in range(61, 64)] == [1, 1, 1]


def ramp_after(b: Bench, frames_per_cycle: int = 60, controlword: int | None = None) -> list[int]:
    torques = []
    for _ in range(frames_per_cycle):
        sw, tq, _ = tpdo1(b.master.cycle(controlword, 300))
        torques.append(tq)
        if cia402.decode_state(sw) is not S.QUICK_STOP_ACTIVE:
            break
    return torques


def test_rpdo_timeout_emcy_and_quick_stop_ramp() -> None:
    cfg = make_config(drive={"torque_slope_permille_s": 10000}, emulator={"sync_timeout_periods": 5})
    with Bench(cfg, canopen_master=False) as b:
        b.start()
        b.enable()
        for _ in range(3):
            b.master.cycle(OE, 300)
        seen = []
        for _ in range(5):
            f = b.master.cycle(None)  # SYNC only: the controller stopped sending RPDO1
            seen.append(emcys(f))
            sw, tq, _ = tpdo1(f)
        assert seen[:4] == [[]] * 4
        assert seen[4] == [(cia301.EMCY_RPDO_TIMEOUT, 0x11)]  # communication + generic error bits
        assert cia402.decode_state(sw) is S.QUICK_STOP_ACTIVE and tq == 290  # 10 per-mille per 1 ms period
        torques = ramp_after(b)
        assert torques == list(range(280, -1, -10))
        assert b.drive.state is S.SWITCH_ON_DISABLED and b.drive.applied_torque == 0.0
        assert b.drive.statusword & cia402.SW_WARNING


def test_sync_timeout_emcy_and_ramp_without_syncs() -> None:
    cfg = make_config(drive={"torque_slope_permille_s": 10000}, emulator={"sync_timeout_periods": 5})
    with Bench(cfg, canopen_master=False) as b:
        b.start()
        b.enable()
        b.master.cycle(OE, 300)
        b.clock.advance(0.0045)
        assert emcys(b.master.step()) == []
        b.clock.advance(0.001)  # 5.5 periods without SYNC
        assert emcys(b.master.step()) == [(cia301.EMCY_RPDO_TIMEOUT, 0x11)]
        assert b.drive.state is S.QUICK_STOP_ACTIVE
        b.clock.advance(0.010)
        b.master.step()
        assert b.drive.torque.applied_raw == pytest.approx(190, abs=1)  # 1 ms + 10 ms of ramp, no SYNC
        b.clock.advance(0.025)
        b.master.step()
        assert b.drive.state is S.SWITCH_ON_DISABLED and b.drive.applied_torque == 0.0


def test_heartbeat_loss_emcy_and_quick_stop() -> None:
    with Bench() as b:
        b.start()
        with b.serving():
            b.node.sdo[0x1016][1].raw = (0x7F << 16) | 20  # watch node 127, 20 ms
        b.master.step()
        b.enable()
        for k in range(30):
            if k % 10 == 0:
                b.master.send(0x77F, b"\x05")
            assert emcys(b.master.cycle(OE, 300)) == []
        frames = []
        for _ in range(15):
            frames += b.master.cycle(OE, 300)
        assert emcys(frames) == [(cia301.EMCY_HEARTBEAT_LOSS, 0x11)]
        assert b.drive.state is S.QUICK_STOP_ACTIVE
        assert b.drive.torque.applied_raw < 300
        ramp_after(b, controlword=OE)
        assert b.drive.state is S.SWITCH_ON_DISABLED  # 0x0F does not leave quick stop (0x605A = 2)


def test_quick_stop_by_controlword_ramps_with_torque_slope() -> None:
    with Bench() as b:
        b.start()
        with b.serving():
            b.node.sdo[0x6087].raw = 50000  # 50 per-mille per period
        b.master.step()
        b.enable()
        b.master.cycle(OE, -300)
        torques = []
        for _ in range(10):
            sw, tq, _ = tpdo1(b.master.cycle(cia402.CW_QUICK_STOP, -300))
            torques.append(tq)
        assert torques[:7] == [-250, -200, -150, -100, -50, 0, 0]
        assert cia402.decode_state(sw) is S.SWITCH_ON_DISABLED


def test_fault_reaction_fault_and_reset_edge_over_rpdo() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.enable()
        b.master.cycle(OE, 100)
        b.drive.raise_fault(cia301.EMCY_OVERCURRENT)
        f = b.master.cycle(OE, 100)
        assert emcys(f) == [(cia301.EMCY_OVERCURRENT, 0x03)]
        for _ in range(20):
            sw, tq, _ = tpdo1(b.master.cycle(OE, 100))
        assert cia402.decode_state(sw) is S.FAULT and tq == 0
        sw, _, _ = tpdo1(b.master.cycle(cia402.CW_FAULT_RESET, 0))  # edge from 0x0F: reset
        assert cia402.decode_state(sw) is S.SWITCH_ON_DISABLED
        b.drive.raise_fault()
        for _ in range(3):
            f = b.master.cycle(cia402.CW_FAULT_RESET, 0)  # level held: no second reset
        assert cia402.decode_state(tpdo1(f)[0]) is S.FAULT
        b.master.cycle(0, 0)
        f = b.master.cycle(cia402.CW_FAULT_RESET, 0)
        assert cia402.decode_state(tpdo1(f)[0]) is S.SWITCH_ON_DISABLED
        assert emcys(f) == [(0x0000, 0)]  # error reset
        assert b.drive.objs.value(0x1001) == 0 and b.drive.objs.value(0x603F) == 0


def test_malformed_rpdo_counted_not_applied() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.enable()
        b.master.cycle(OE, 100)
        f = []
        for data in (b"\x0f\x00\xf4", b"\x0f\x00\xf4\x01\x00", b""):
            b.master.send(0x201, data)
            f += b.master.cycle(None)
        assert b.drive.counters.malformed_rpdos == 3
        assert b.drive.objs.value(0x2000, 3) == 3  # also readable over SDO (manufacturer diagnostics)
        assert emcys(f) == [(cia301.EMCY_PDO_LENGTH, 0x11)]  # once per episode
        assert b.drive.torque.applied_raw == 100
        b.master.cycle(OE, 120)
        b.master.send(0x201, b"\x00")
        f = b.master.cycle(None)
        assert emcys(f) == [(cia301.EMCY_PDO_LENGTH, 0x11)] and b.drive.torque.applied_raw == 120


def test_unknown_and_hostile_frames_never_crash() -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.enable()
        b.master.send(0x123, b"\x01\x02")
        b.master.send(0x7E5, b"")
        b.cycle_bus.send(can.Message(arbitration_id=0x201, is_extended_id=True, data=b"\x0f\x00\x00\x10"))
        b.cycle_bus.send(can.Message(arbitration_id=0x201, is_remote_frame=True, dlc=4, is_extended_id=False))
        b.master.cycle(OE, 10)
        assert b.drive.counters.ignored_frames == 4
        assert b.drive.torque.applied_raw == 10
        rng = random.Random(7)
        for _ in range(3000):
            cob = rng.choice([0x000, 0x080, 0x201, 0x601, 0x77F, rng.randrange(0x800)])
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
            b.master.send(cob, data)
            b.clock.advance(rng.random() * 0.002)
            b.master.step()
        assert b.drive.counters.internal_errors == 0


def test_record_file(tmp_path) -> None:
    with Bench(canopen_master=False) as b:
        b.start()
        b.enable(torque_raw=50)
        for _ in range(10):
            b.master.cycle(OE, 50)
        b.drive.save_record(tmp_path / "rec")
    with np.load(tmp_path / "rec") as z:
        assert z["x"].shape == (13, 4) and z["t"].shape == (13,)
        assert z["tau"][-1] == pytest.approx(0.05)
        assert z["statusword"][-1] & 0x6F == 0x27
        assert int(z["meta_syncs"]) == 13 and float(z["meta_period"]) == b.drive.period
        assert str(z["meta_clock"]) == "sync"


def test_wall_clock_latches_at_the_sync_receive_stamp_not_when_handled() -> None:
    """A drive process that gets to a SYNC late (here 30 ms) still samples at the SYNC's receive time, as a
    drive's hardware latch does: its record holds the bus stamp on the drive clock, not the handling time."""
    import time
    import uuid

    from emulator.drive import DriveNode

    cfg = make_config(emulator={"clock": "wall"})
    channel = f"latch-{uuid.uuid4().hex[:8]}"
    drive_bus, master = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    try:
        drive = DriveNode(cfg, drive_bus)  # the process's own clock, time.monotonic
        drive.start()
        while drive.poll(0.0):
            pass
        sent = time.monotonic()
        master.send(can.Message(arbitration_id=cia301.SYNC_ID, dlc=0, data=b"", is_extended_id=False))
        time.sleep(0.03)
        drive.poll(0.0)
        handled = time.monotonic()
        wall = drive.recorder.arrays()["wall"]
        assert len(wall) == 1
        assert abs(wall[0] - sent) < 0.005 and handled - wall[0] > 0.025
    finally:
        drive_bus.shutdown()
        master.shutdown()
