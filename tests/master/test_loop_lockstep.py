"""The control cycle in lockstep with a drive on python-can's virtual bus, with an injected clock and timer."""

from __future__ import annotations

import itertools
import time

import can
import numpy as np
import pytest

from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig, RunConfig
from flexrt.errors import BringUpError, SafetyStop
from flexrt.master.bringup import DriveSession, bringup_filters
from flexrt.master.loop import ControlLoop, Phase, loop_filters
from flexrt.master.records import FLAG_BAD_FRAME, FLAG_MISSED, FLAG_OVERRUN, FLAG_STOPPING
from flexrt.model.build import drive_scaling
from flexrt.protocol import cia301
from tests.support.clock import FakeClock
from tests.support.config import make_config
from tests.support.fakedrive import FakeDrive, Knobs
from tests.support.lockstep import FakeTimer, LockstepBus, assert_safe_end
from tests.support.pd import PdStep

_channels = itertools.count()


class Rig:
    def __init__(self, cfg: RunConfig | None = None, knobs: Knobs | None = None, duration: float = 0.1) -> None:
        self.cfg = cfg = cfg or make_config(drive={"pdo_layout": "standard"})  # the fake drive sends TPDO1-3
        channel = f"lockstep-{next(_channels)}"
        self.drive = FakeDrive(cfg, channel, knobs=knobs)
        self.sniffer = can.Bus(interface="virtual", channel=channel)
        bus_cfg = BusConfig("virtual", channel)
        self.clock = FakeClock()
        self.loop_bus = LockstepBus(channel, self.clock, self.drive.process, loop_filters(1))
        self.session = DriveSession(cfg, open_bus(bus_cfg, bringup_filters(1)))
        self.session.bring_up()
        end = time.monotonic() + 2.0
        while self.drive.nmt != cia301.HB_OPERATIONAL and time.monotonic() < end:  # NMT start crosses a thread
            time.sleep(0.001)
        self.step = PdStep(cfg)
        self.loop = ControlLoop(cfg, self.loop_bus, self.step, drive_scaling(cfg), duration=duration,
                                clock=self.clock)
        self.timer = FakeTimer(cfg.period, self.clock)

    def frames(self) -> list[can.Message]:
        out = []
        while (m := self.sniffer.recv(0.0)) is not None:
            out.append(m)
        return out

    def close(self) -> None:
        self.session.close()
        self.loop_bus.shutdown()
        self.drive.close()
        self.sniffer.shutdown()


@pytest.fixture
def rig_factory():
    rigs: list[Rig] = []

    def make(**kw: object) -> Rig:
        r = Rig(**kw)  # type: ignore[arg-type]
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()


def test_phases_by_hand_enable_then_control(rig_factory) -> None:
    rig = rig_factory()
    loop, clock, T = rig.loop, rig.clock, rig.cfg.period
    seen_cw = []
    for _ in range(6):
        clock.t += T
        loop.begin_cycle(1, clock(), clock())
        loop.send_sync()  # the drive answers inside (lockstep)
        assert loop.collect(clock())
        loop.command()
        seen_cw.append(loop.controlword)
        if loop.phase is Phase.CONTROL:
            break
    # 0x00 until switch on disabled is seen, then 0x06, 0x07, 0x0F each after its confirmation
    assert seen_cw == [0x06, 0x07, 0x0F, 0x0F]
    assert loop.phase is Phase.CONTROL and loop.k == 0 and rig.step.calls == [0]
    rec = loop.records
    assert rec.k[rec.n - 1] == 0 and rec.control_start_cycle == loop.cycle
    assert rig.drive.state == "OE"


def test_run_completes_tracks_and_ends_safely(rig_factory) -> None:
    rig = rig_factory(duration=0.3)
    result = rig.loop.run(rig.timer)
    assert result.completed and result.reason == "completed"
    rec = rig.loop.records
    ctl = rec.k[: rec.n] >= 0
    assert ctl.sum() == 300
    assert np.array_equal(rec.k[: rec.n][ctl], np.arange(300))
    y = rec.y[: rec.n][ctl]
    assert abs(y[-1] - 0.5) < 0.1  # the PD stand-in reached its target through the bus
    assert np.all(np.isfinite(rec.sample_to_command_us[: rec.n][ctl]))
    assert np.allclose(rec.wake_lateness_us[: rec.n][ctl], 2.0)
    assert ((rec.flags[: rec.n] & FLAG_STOPPING) != 0).sum() == 3
    assert_safe_end(rig.frames())
    time.sleep(0.05)  # the drive handles NMT in its network thread
    assert rig.drive.state == "SOD" and rig.drive.nmt == cia301.HB_PRE_OPERATIONAL


def test_missed_samples_stop_after_k(rig_factory) -> None:
    rig = rig_factory(duration=1.0)
    loop = rig.loop
    loop.run_until = None
    rig.drive.k.respond = True
    class Silencing(PdStep):  # silences the drive once control runs
        def __call__(self, k: int, y: float | None) -> float:
            if k == 10:
                rig.drive.k.respond = False
            return super().__call__(k, y)

    loop.step = Silencing(rig.cfg)
    with pytest.raises(SafetyStop, match=r"no samples from drive node 1 for 5 periods"):
        loop.run(rig.timer)
    rec = loop.records
    assert ((rec.flags[: rec.n] & FLAG_MISSED) != 0).sum() >= 5
    assert_safe_end(rig.frames())


def test_fault_bit_stops(rig_factory) -> None:
    rig = rig_factory(knobs=Knobs(fault_at_sync=30))
    with pytest.raises(SafetyStop, match=r"drive node 1 reports a fault \(statusword 0x0208\)"):
        rig.loop.run(rig.timer)
    assert_safe_end(rig.frames())


def test_emcy_stops(rig_factory) -> None:
    rig = rig_factory(knobs=Knobs(emcy_at_sync=40))
    with pytest.raises(SafetyStop, match=r"EMCY from drive node 1: code 0x7305 \(encoder fault\)"):
        rig.loop.run(rig.timer)
    assert_safe_end(rig.frames())


def test_emcys_during_the_stop_do_not_abort_its_syncs(rig_factory) -> None:
    """A drive that keeps sending EMCYs: the stop sequence still follows each command with a SYNC (the drive
    applies RPDO values at SYNC), so torque 0, 0x06 and 0x00 really take effect."""
    rig = rig_factory(knobs=Knobs(emcy_from_sync=40))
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


def test_bad_dlc_is_counted_not_used(rig_factory) -> None:
    rig = rig_factory(knobs=Knobs(bad_dlc_at_sync=20), duration=0.05)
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


def test_enable_timeout_names_the_state(rig_factory) -> None:
    rig = rig_factory(knobs=Knobs(stuck_state="RTSO"))
    rig.loop.enable_cycles = 20
    with pytest.raises(BringUpError, match=r"enabling step 'switch on \(0x07\)': drive node 1 still in "
                                           r"'ready to switch on'"):
        rig.loop.run(rig.timer)
    assert_safe_end(rig.frames())


def test_persistent_send_failure_stops(rig_factory) -> None:
    rig = rig_factory(duration=0.2)
    orig = rig.loop.command

    def command() -> None:
        if rig.loop.k == 20:
            rig.loop_bus.fail_sends = 3
        orig()

    rig.loop.command = command  # type: ignore[method-assign]
    with pytest.raises(SafetyStop, match=r"CAN transmit failing \(3 in consecutive cycles\)"):
        rig.loop.run(rig.timer)
    assert rig.loop.send_failures == 3
    assert_safe_end(rig.frames())


def test_stop_request_ends_with_the_stop_sequence(rig_factory) -> None:
    rig = rig_factory(duration=1.0)
    orig = rig.loop.command

    def command() -> None:
        orig()
        if rig.loop.k == 50:
            rig.loop.request_stop("stopped by SIGINT", 2)

    rig.loop.command = command  # type: ignore[method-assign]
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

    rig.loop.step = Boom(rig.cfg)
    with pytest.raises(ZeroDivisionError):
        rig.loop.run(rig.timer)
    assert_safe_end(rig.frames())
    assert rig.drive.state == "SOD"


def test_following_error_beyond_the_limit_stops_safely(rig_factory) -> None:
    """The law drives the arm away from the reference (PD to -0.5 rad while x1d rises to +0.5 rad): past
    hil.max_following_error the loop stops, and the drive ends at torque 0, shut down."""
    cfg = make_config(drive={"pdo_layout": "standard"}, hil={"max_following_error": 0.05})
    rig = rig_factory(cfg=cfg, duration=0.5)
    rig.loop.step = PdStep(rig.cfg, target=-0.5)
    with pytest.raises(SafetyStop, match=r"following error -0\.0[5-9]\d rad at t = 0\.\d{3} s, beyond "
                                         r"hil\.max_following_error 0\.05 rad"):
        rig.loop.run(rig.timer)
    assert_safe_end(rig.frames())
    rec = rig.loop.records
    ctl = rec.k[: rec.n] >= 0
    assert 0 < ctl.sum() < 500  # stopped well before the end

