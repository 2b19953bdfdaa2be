"""The control cycle in lockstep with the real emulated drive (``emulator.drive.DriveNode``) on the virtual bus."""

from __future__ import annotations

import uuid

import can
import numpy as np
import pytest

from emulator.drive import DriveNode
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig
from flexrt.errors import SafetyStop
from flexrt.master.bringup import DriveSession, bringup_filters
from flexrt.master.loop import ControlLoop, loop_filters
from flexrt.model.build import drive_scaling
from tests.support.clock import FakeClock
from tests.support.config import make_config
from tests.support.drive import Serving
from tests.support.lockstep import FakeTimer, LockstepBus, assert_safe_end, drain, poller
from tests.support.pd import PdStep


@pytest.fixture
def bench():
    # the stand-in PD holds 0.5 rad and ignores the config's sine reference: no following-error limit here
    cfg = make_config(drive={"heartbeat_timeout_ms": 60000},
                                        hil={"duration": 0.3, "max_missed": 5, "realtime": False,
                                             "max_following_error": None})
    channel = f"emu-loop-{uuid.uuid4().hex[:8]}"
    clock = FakeClock()
    drive_bus = can.Bus(interface="virtual", channel=channel)
    sniffer = can.Bus(interface="virtual", channel=channel)
    drive = DriveNode(cfg, drive_bus, clock=clock)
    bus_cfg = BusConfig("virtual", channel)
    loop_bus = LockstepBus(channel, clock, poller(drive), loop_filters(1))
    session = DriveSession(cfg, open_bus(bus_cfg, bringup_filters(1)))
    drive.start()
    with Serving(drive):
        session.bring_up()
    poller(drive)()  # NMT start
    loop = ControlLoop(cfg, loop_bus, PdStep(cfg), drive_scaling(cfg), clock=clock)
    yield cfg, drive, loop, FakeTimer(cfg.period, clock), sniffer  # type: ignore[arg-type]
    session.close()
    loop_bus.shutdown()
    drive_bus.shutdown()
    sniffer.shutdown()


def test_bringup_enable_control_and_safe_stop_with_the_emulator(bench) -> None:
    cfg, drive, loop, timer, sniffer = bench
    result = loop.run(timer)
    assert result.completed, result.reason
    rec = loop.records
    ctl = rec.k[: rec.n] >= 0
    assert ctl.sum() == 300 and loop.missed == 0 and loop.bad_frames == 0
    y = rec.y[: rec.n][ctl]
    assert np.all(np.isfinite(y)) and np.max(np.abs(y)) < 5.0  # bounded under the PD stand-in
    assert np.all(rec.statusword[: rec.n][ctl] & 0x6F == 0x27)
    assert_safe_end(drain(sniffer))
    poller(drive)()
    assert drive.state.name == "SWITCH_ON_DISABLED" and not drive.torque_enabled


def test_emulator_fault_stops_the_loop(bench) -> None:
    cfg, drive, loop, timer, sniffer = bench
    orig = loop.command

    def command() -> None:
        orig()
        if loop.k == 30:
            drive.raise_fault()

    loop.command = command  # type: ignore[method-assign]
    with pytest.raises(SafetyStop, match=r"EMCY from drive node 1: code 0x8A00|reports a fault"):
        loop.run(timer)
    assert_safe_end(drain(sniffer))
