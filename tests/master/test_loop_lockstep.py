"""The control loop in lockstep with the real emulated drive (``emulator.drive.DriveNode``) on python-can's virtual
bus, with an injected clock and timer, in the shipped compact PDO layout (``make_config()`` defaults).

Failures are injected the way they would meet the system: from the SYNC callback, at a given SYNC number (the drive
faults, goes silent, loses a SYNC; the transmit queue fills), or as real frames from a second node on the bus (an
EMCY, a wrong-DLC or stale TPDO, an error frame, another master's NMT command).
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest
import yaml

from flexrt.bus.resolve import exact_filters
from flexrt.config import RunConfig
from flexrt.control.runtime import build_control_step
from flexrt.errors import BringUpError, SafetyStop
from flexrt.master.cycle.loop import Phase, loop_filters
from flexrt.master.cycle.ownframes import OwnFrames
from flexrt.master.records import (
    FLAG_BAD_FRAME,
    FLAG_LATE_FRAME,
    FLAG_MISSED,
    FLAG_OVERRUN,
    FLAG_SEND_FAILED,
    FLAG_STOPPING,
)
from flexrt.model.build import drive_scaling
from flexrt.protocol import cia301, cia402, codec
from flexrt.protocol.cia402 import DriveState
from tests.support.config import make_config
from tests.support.lockstep import assert_safe_end, drain, poller, rpdos
from tests.support.pd import PdStep
from tests.support.rig import Rig, at

ROOT = Path(__file__).resolve().parents[2]
DESIGN_A = yaml.safe_load((ROOT / "config" / "default.yaml").read_text())["controllers"]["design_a"]
TPDO1 = cia301.TPDO1_BASE + 1
EMCY = cia301.EMCY_BASE + 1
ERR_CRTL = 0x004  # SocketCAN error class "controller problems" (CAN_ERR_CRTL)


def design_a_config(**hil: object) -> RunConfig:
    """make_config() with the shipped controller (it tracks the smooth step on the emulated plant)."""
    return make_config(controllers={"design_a": DESIGN_A}, hil=dict(hil))




def assert_row_finished(rig: Rig, controlword: int = cia402.CW_ENABLE_OPERATION, flags: int = 0) -> int:
    """The stopping cycle's row was finished (once, before the raise): controlword sent, flags, a finite u."""
    rec = rig.loop.records
    i = rig.stopped_row()
    assert rec.controlword[i] == controlword
    assert rec.flags[i] & flags == flags
    assert np.isfinite(rec.u[i])
    return i




# ------------------------------------------------------------------ the normal run


def test_phases_by_hand_enable_then_control(rig_factory) -> None:
    rig = rig_factory()
    loop, clock, T = rig.loop, rig.clock, rig.cfg.period
    cycle = loop.cycle
    seen_cw = []
    for _ in range(6):
        clock.t += T
        cycle.begin(1, clock(), clock())
        assert cycle.read(clock()) is None  # SYNC: the drive answers inside (lockstep)
        assert cycle.inbox.sample.complete
        assert cycle.write(cycle.update()) is None
        seen_cw.append(loop.controlword)
        if loop.phase is Phase.CONTROL:
            break
    # 0x00 until switch on disabled is seen, then 0x06, 0x07, 0x0F each after its confirmation
    assert seen_cw == [0x06, 0x07, 0x0F, 0x0F]
    assert loop.phase is Phase.CONTROL and loop.k == 0 and rig.step.calls == [0]
    rec = loop.records
    assert rec.k[rec.n - 1] == 0 and rec.control_start_cycle == cycle.index
    assert rig.drive.state is DriveState.OPERATION_ENABLED


def test_run_completes_tracks_and_ends_safely(rig_factory) -> None:
    cfg = design_a_config()
    rig = rig_factory(cfg, duration=0.3, step=build_control_step(cfg, "design_a"))
    result = rig.loop.run(rig.timer)
    assert result.completed and result.reason == "completed"
    loop, rec = rig.loop, rig.loop.records
    ctl = rec.k[: rec.n] >= 0
    assert ctl.sum() == 300 and loop.missed == 0 and loop.bad_frames == 0 and loop.late_frames == 0
    assert np.array_equal(rec.k[: rec.n][ctl], np.arange(300))
    y = rec.y[: rec.n][ctl]
    assert np.all(np.isfinite(y)) and abs(y[-1] - 0.5) < 0.1  # the step reached its target through the bus
    assert np.all(rec.statusword[: rec.n][ctl] & 0x6F == 0x27)
    assert np.all(np.isfinite(rec.sample_to_command_us[: rec.n][ctl]))
    assert np.allclose(rec.wake_lateness_us[: rec.n][ctl], 2.0)
    assert ((rec.flags[: rec.n] & FLAG_STOPPING) != 0).sum() == 3
    assert_safe_end(rig.frames())
    poller(rig.drive)()  # the stop's NMT pre-operational
    assert rig.drive.state is DriveState.SWITCH_ON_DISABLED and not rig.drive.torque_enabled
    assert rig.drive.nmt.state.value == cia301.HB_PRE_OPERATIONAL


def test_torque_actual_is_the_torque_the_drive_applied(rig_factory, tmp_path: Path) -> None:
    """0x6077 torque actual is signed: the records' tau_actual is the torque the drive applied at each SYNC, the
    negative ones (and the -1 N m saturation) included."""
    cfg = design_a_config()
    rig = rig_factory(cfg, duration=0.3, step=build_control_step(cfg, "design_a"))
    assert rig.loop.run(rig.timer).completed
    rig.drive.save_record(tmp_path / "plant.npz")
    applied = np.load(tmp_path / "plant.npz")["tau"]  # one row per SYNC, as the records have one per cycle
    rec = rig.loop.records
    assert len(applied) == rec.n
    ctl = rig.control_rows()
    tau = rec.tau_actual[ctl]
    assert (tau < -0.1).sum() > 20 and tau.min() == -1.0  # the run brakes hard
    np.testing.assert_array_equal(tau, applied[ctl])


@pytest.mark.parametrize("arrival", ["after its sync", "before the next sync"])
def test_a_tpdo_of_an_earlier_cycle_is_counted_not_used(rig_factory, tmp_path: Path, arrival: str) -> None:
    """A copy of the drive's TPDO1 of SYNC 29 arrives again in cycle 30, stamped on the bus before SYNC 30 (a
    gateway delivering its buffer late), or after the drive's answer to SYNC 30, once that cycle's sample is in
    (it is drained in cycle 31). Either way it is counted as late and the sample is the drive's fresh one."""
    rig = rig_factory()
    tpdo1s: list[can.Message] = []

    def keep(n: int) -> None:
        tpdo1s.extend(m for m in drain(rig.sniffer) if m.arbitration_id == TPDO1)

    def resend(n: int) -> None:
        if n == 30:
            old = tpdo1s[-1]  # the drive's answer to SYNC 29
            rig.send(TPDO1, bytes(old.data), timestamp=old.timestamp if arrival == "after its sync" else None)

    rig.after.append(keep)
    (rig.before if arrival == "after its sync" else rig.after).insert(0, resend)
    assert rig.loop.run(rig.timer).completed
    rec, loop = rig.loop.records, rig.loop
    late_row = 29 if arrival == "after its sync" else 30  # row = cycle index = SYNC number - 1
    assert loop.late_frames == 1 and np.flatnonzero(rec.flags[: rec.n] & FLAG_LATE_FRAME).tolist() == [late_row]
    assert loop.missed == 0
    rig.drive.save_record(tmp_path / "plant.npz")
    sampled = np.load(tmp_path / "plant.npz")["link_counts"]  # what the drive sent at each SYNC
    scaling = drive_scaling(rig.cfg)
    fresh = np.array([scaling.link_rad(int(counts)) for counts in sampled])
    assert len(fresh) == rec.n and rec.y[28] != rec.y[29]  # the arm moves: a period-old sample would show
    ctl = rig.control_rows()
    np.testing.assert_array_equal(rec.y[ctl], fresh[ctl])  # every row has its own SYNC's sample


# ------------------------------------------------------------------ watchdogs


def test_missed_samples_stop_after_k(rig_factory) -> None:
    rig = rig_factory(duration=1.0)

    class Silencing(PdStep):  # silences the drive once control runs
        def __call__(self, k: int, y: float | None) -> float:
            if k == 10:
                rig.silent = True
            return super().__call__(k, y)

    rig.loop.cycle.step = Silencing(rig.cfg)
    with pytest.raises(SafetyStop, match=r"no samples from drive node 1 for 5 periods"):
        rig.loop.run(rig.timer)
    rec = rig.loop.records
    assert ((rec.flags[: rec.n] & FLAG_MISSED) != 0).sum() >= 5
    assert_row_finished(rig, flags=FLAG_MISSED)
    frames = rig.frames()
    assert_safe_end(frames)
    # the held command still went out in the stopping cycle, before the stop's torque 0
    assert rpdos(frames)[-4][0] == cia402.CW_ENABLE_OPERATION


def test_fault_bit_stops(rig_factory) -> None:
    """A drive fault whose EMCY the loop never hears (the loop's bus without the EMCY filter): the statusword's
    fault bit stops the run (Fault reaction active, warning bit set)."""
    rig = rig_factory(can_filters=exact_filters([TPDO1, cia301.HEARTBEAT_BASE + 1]))
    rig.before.append(at(30, lambda: rig.drive.raise_fault(cia301.EMCY_ENCODER)))
    with pytest.raises(SafetyStop, match=r"drive node 1 reports a fault \(statusword 0x029F\)"):
        rig.loop.run(rig.timer)
    assert_row_finished(rig)
    assert_safe_end(rig.frames())


def test_leaving_operation_enabled_stops(rig_factory) -> None:
    rig = rig_factory()
    rig.before.append(at(30, lambda: rig.drive.sm.quick_stop()))  # e.g. the drive's quick-stop input
    with pytest.raises(SafetyStop, match=r"drive node 1 left operation enabled: 'quick stop active' "
                                         r"\(statusword 0x0217\)"):
        rig.loop.run(rig.timer)
    assert_row_finished(rig)
    assert_safe_end(rig.frames())


@pytest.mark.parametrize(("source", "code", "pattern"), [
    ("drive", cia301.EMCY_ENCODER, r"EMCY from drive node 1: code 0x7305 \(encoder fault\)"),
    ("drive", cia301.EMCY_CONTROL, r"EMCY from drive node 1: code 0x8A00 \(control\)"),
    ("bus", 0x2220, r"EMCY from drive node 1: code 0x2220 \(over-current\), error register 0x01"),
])
def test_emcy_stops(rig_factory, source: str, code: int, pattern: str) -> None:
    rig = rig_factory()
    if source == "drive":  # an internal fault of the drive: EMCY, then fault reaction
        rig.before.append(at(40, lambda: rig.drive.raise_fault(code)))
    else:
        rig.before.append(at(40, lambda: rig.send(EMCY, codec.EMCY.pack(code, 0x01, bytes(5)))))
    with pytest.raises(SafetyStop, match=pattern):
        rig.loop.run(rig.timer)
    assert_row_finished(rig)
    assert_safe_end(rig.frames())


def test_emcy_error_reset_and_malformed_emcy_do_not_stop(rig_factory) -> None:
    rig = rig_factory()
    rig.before.append(at(20, lambda: rig.send(EMCY, codec.EMCY.pack(cia301.EMCY_NO_ERROR, 0, bytes(5)))))
    rig.before.append(at(30, lambda: rig.send(EMCY, b"\x05\x73\x01")))  # DLC 3
    assert rig.loop.run(rig.timer).completed
    assert rig.loop.bad_frames == 1 and rig.loop.records.flags[29] & FLAG_BAD_FRAME


def test_emcys_during_the_stop_do_not_abort_its_syncs(rig_factory) -> None:
    """A node that keeps sending EMCYs: the stop sequence still follows each command with a SYNC (the drive
    applies RPDO values at SYNC), so torque 0, 0x06 and 0x00 really take effect."""
    rig = rig_factory()
    rig.after.append(lambda n: n >= 40 and rig.send(EMCY, codec.EMCY.pack(cia301.EMCY_ENCODER, 0x01, bytes(5))))
    with pytest.raises(SafetyStop, match=r"EMCY from drive node 1"):
        rig.loop.run(rig.timer)
    frames = rig.frames()
    assert_safe_end(frames)
    ids = [m.arbitration_id for m in frames]
    rpdo_at = [i for i, m in enumerate(frames) if m.arbitration_id == 0x201]
    nmt_at = max(i for i, m in enumerate(frames) if m.arbitration_id == cia301.NMT_ID)
    # torque 0, 0x06, 0x00, NMT pre-operational: a SYNC between each and the next
    marks = [*rpdo_at[-3:], nmt_at]
    for a, b in zip(marks, marks[1:], strict=False):
        assert cia301.SYNC_ID in ids[a + 1:b], "a stop command without a SYNC after it is never applied"
    poller(rig.drive)()
    assert rig.drive.state is DriveState.SWITCH_ON_DISABLED and not rig.drive.torque_enabled


def test_bad_dlc_is_counted_not_used(rig_factory) -> None:
    """The drive's answer to SYNC 20 arrives cut to 4 bytes: the drive loses that SYNC and a second node puts the
    4-byte TPDO1 on the bus in its place."""
    rig = rig_factory(duration=0.05)
    rig.lost_syncs.add(20)
    rig.after.append(at(20, lambda: rig.send(TPDO1, codec.TPDO_COMPACT.pack(0x0237, 12345, -7)[:4])))
    assert rig.loop.run(rig.timer).completed
    rec = rig.loop.records
    bad = np.flatnonzero(rec.flags[: rec.n] & FLAG_BAD_FRAME)
    assert rig.loop.bad_frames == 1 and len(bad) == 1
    assert rec.flags[bad[0]] & FLAG_MISSED  # the sample was incomplete: not used
    assert rig.loop.missed == 1


def test_overrun_skips_periods_never_bursts(rig_factory) -> None:
    rig = rig_factory(duration=0.05)
    rig.timer.stalls = {20: 3}
    assert rig.loop.run(rig.timer).completed
    rec = rig.loop.records
    over = np.flatnonzero(rec.flags[: rec.n] & FLAG_OVERRUN)
    assert len(over) == 1 and rec.skipped[over[0]] == 3
    assert rig.loop.overruns == 1 and rig.loop.skipped == 3
    # k and the cycle index jump by 4 at the overrun: no catch-up cycles
    assert rec.cycle[over[0]] - rec.cycle[over[0] - 1] == 4
    syncs = sum(1 for m in rig.frames() if m.arbitration_id == cia301.SYNC_ID)
    assert syncs == rec.n
    assert rig.loop.missed == 0  # the drive follows the SYNC grid across the gap


def test_enable_timeout_names_the_state(rig_factory) -> None:
    rig = rig_factory()
    rig.drive.sm.main_power = False  # the drive refuses switch on: it stays in ready to switch on
    rig.loop.enable_cycles = 20
    with pytest.raises(BringUpError, match=r"enabling step 'switch on \(0x07\)': drive node 1 still in "
                                           r"'ready to switch on'"):
        rig.loop.run(rig.timer)
    assert_row_finished(rig, controlword=cia402.CW_SWITCH_ON)
    assert_safe_end(rig.frames())


def test_a_drive_in_fault_ends_the_handshake(rig_factory) -> None:
    rig = rig_factory()
    rig.before.append(at(2, lambda: rig.drive.raise_fault(cia301.EMCY_OVERCURRENT)))
    with pytest.raises(SafetyStop, match=r"EMCY from drive node 1: code 0x2220"):  # the EMCY comes first
        rig.loop.run(rig.timer)
    rig2 = rig_factory(can_filters=exact_filters([TPDO1, cia301.HEARTBEAT_BASE + 1,  # ... unless it is lost
                                                  *OwnFrames(1).watched]))
    rig2.before.append(at(2, lambda: rig2.drive.raise_fault(cia301.EMCY_OVERCURRENT)))
    with pytest.raises(BringUpError, match=r"enabling: drive node 1 is in 'fault' \(statusword 0x0208\)"):
        rig2.loop.run(rig2.timer)
    assert_row_finished(rig2, controlword=cia402.CW_SHUTDOWN)
    assert_safe_end(rig2.frames())


def test_persistent_send_failure_stops(rig_factory) -> None:
    rig = rig_factory(duration=0.2)

    def fill_queue(n: int) -> None:
        if rig.loop.k == 19:  # SYNC of control sample 20
            rig.loop_bus.fail_sends = 3

    rig.before.append(fill_queue)
    with pytest.raises(SafetyStop, match=r"CAN transmit failing \(3 in consecutive cycles\)"):
        rig.loop.run(rig.timer)
    assert rig.loop.send_failures == 3
    assert_row_finished(rig, flags=FLAG_SEND_FAILED)
    assert_safe_end(rig.frames())


def test_heartbeat_loss_stops(rig_factory) -> None:
    """The drive falls silent but the loop is told to wait (many misses allowed): its heartbeat watchdog
    (max(3 x 0x1017, 0x1016) = 0.3 s) ends the run."""
    rig = rig_factory(make_config(supervision={"max_missed": 10_000, "max_following_error": None}), duration=1.0)
    rig.before.append(at(30, lambda: setattr(rig, "silent", True)))
    with pytest.raises(SafetyStop, match=r"no heartbeat from drive node 1 for 0\.3 s"):
        rig.loop.run(rig.timer)
    # the last heartbeat came within one heartbeat period (0.1 s) before the silence, the stop 0.3 s after it
    assert 200 <= rig.loop.missed <= 301
    assert_row_finished(rig)  # the heartbeat watchdog comes before the sample's
    assert_safe_end(rig.frames())


def test_drive_leaving_nmt_operational_stops(rig_factory) -> None:
    """The drive goes to NMT pre-operational by itself (as its 0x1029 error behaviour would): its PDOs end and its
    heartbeat says so."""
    rig = rig_factory(make_config(supervision={"max_missed": 10_000, "max_following_error": None}), duration=1.0)
    preop = can.Message(arbitration_id=cia301.NMT_ID, data=codec.NMT.pack(cia301.NMT_PRE_OPERATIONAL, 1),
                        is_extended_id=False)
    rig.before.append(at(40, lambda: rig.drive.nmt_effects.on_command(preop, rig.clock())))
    with pytest.raises(SafetyStop, match=r"drive node 1 left NMT operational \(heartbeat: pre-operational\)"):
        rig.loop.run(rig.timer)
    assert_row_finished(rig)  # the heartbeat is read before SYNC: no SYNC, no sample in that cycle
    assert_safe_end(rig.frames())


def test_error_frame_stops(rig_factory) -> None:
    """SocketCAN delivers error frames past the ID filters; the virtual bus filters them by ID, so this loop bus
    lets 0x004 through as well."""
    cfg = make_config()
    rig = rig_factory(cfg, can_filters=loop_filters(1, cfg.drive.pdo_layout) + exact_filters([ERR_CRTL]))
    rig.before.append(at(20, lambda: rig.send(ERR_CRTL, bytes([0, 0x04, 0, 0, 0, 0, 0, 0]), is_error_frame=True)))
    with pytest.raises(SafetyStop, match=r"CAN error frame on the bus \(id 0x00000004, data 0004000000000000\)"):
        rig.loop.run(rig.timer)
    assert_row_finished(rig)
    assert_safe_end(rig.frames())


def test_stop_request_ends_with_the_stop_sequence(rig_factory) -> None:
    rig = rig_factory(duration=1.0)
    rig.after.append(lambda n: rig.loop.k == 50 and rig.loop.request_stop("stopped by SIGINT", 2))
    result = rig.loop.run(rig.timer)
    assert not result.completed and result.signal == 2 and result.reason == "stopped by SIGINT"
    assert_safe_end(rig.frames())


def test_exception_in_the_step_still_stops_safely(rig_factory) -> None:
    rig = rig_factory(duration=1.0)

    class Boom(PdStep):
        def __call__(self, k: int, y: float | None) -> float:
            if k == 5:
                raise ZeroDivisionError("law blew up")
            return 0.1

    rig.loop.cycle.step = Boom(rig.cfg)
    with pytest.raises(ZeroDivisionError):
        rig.loop.run(rig.timer)
    i = assert_row_finished(rig)
    assert rig.loop.records.u[i] == 0.1  # no step output: the held command
    assert_safe_end(rig.frames())
    poller(rig.drive)()
    assert rig.drive.state is DriveState.SWITCH_ON_DISABLED


def test_following_error_beyond_the_limit_stops_safely(rig_factory) -> None:
    """The law drives the arm away from the reference (PD to -0.5 rad while x1d rises to +0.5 rad): past
    supervision.max_following_error the loop stops, and the drive ends at torque 0, shut down."""
    cfg = make_config(supervision={"max_following_error": 0.05})
    rig = rig_factory(cfg, duration=0.5, step=PdStep(cfg, target=-0.5))
    with pytest.raises(SafetyStop, match=r"following error -0\.0[5-9]\d rad at t = 0\.\d{3} s, beyond "
                                         r"supervision\.max_following_error 0\.05 rad"):
        rig.loop.run(rig.timer)
    assert_row_finished(rig)
    assert_safe_end(rig.frames())
    rec = rig.loop.records
    ctl = rec.k[: rec.n] >= 0
    assert 0 < ctl.sum() < 500  # stopped well before the end
    poller(rig.drive)()
    assert rig.drive.state is DriveState.SWITCH_ON_DISABLED and not rig.drive.torque_enabled


def test_divergence_sends_no_such_command(rig_factory) -> None:
    rig = rig_factory(duration=1.0)

    class Diverging(PdStep):
        def __call__(self, k: int, y: float | None) -> float:
            u = super().__call__(k, y)
            if k == 30:
                self.xhat = (float("nan"),) * 4
                return 1e6
            return u

    rig.loop.cycle.step = Diverging(rig.cfg)
    with pytest.raises(SafetyStop, match=r"the controller diverged at t = 0\.030 s"):
        rig.loop.run(rig.timer)
    assert rig.loop.diverged_at == pytest.approx(0.030)
    frames = rig.frames()
    assert_safe_end(frames)
    assert all(abs(raw) <= 1000 for _, raw in rpdos(frames))
    i = assert_row_finished(rig)
    assert rig.loop.records.u[i] == rig.loop.records.u[i - 1]  # the held command, not the diverged one
