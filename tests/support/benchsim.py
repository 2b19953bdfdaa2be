"""The lockstep bench against the offline simulation: the real loop, the real ControlStep and the real emulated drive
in lockstep on the virtual bus, held to ``simulate()`` bit for bit."""

from __future__ import annotations

import dataclasses
import uuid
from pathlib import Path
from typing import Any, NamedTuple

import can
import numpy as np
import pytest

from emulator.drive import DriveNode
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig, RunConfig
from flexrt.control.runtime import build_control_step
from flexrt.errors import SafetyStop
from flexrt.master.bringup.session import DriveSession, bringup_filters
from flexrt.master.cycle.loop import ControlLoop, loop_filters
from flexrt.model.build import drive_scaling
from flexrt.sim.closed_loop import simulate
from tests.support.clock import FakeClock
from tests.support.drive import Serving
from tests.support.lockstep import FakeTimer, LockstepBus, lockstep_config, poller


def run_lockstep(cfg: RunConfig, out: Path, controller: str | None = None, stalls: dict[int, int] | None = None,
                 stop: str | None = None) -> tuple[Path, Path]:
    """Bring-up and the whole run of ``cfg`` with the real loop, step and emulated drive in lockstep on the virtual
    bus (``stalls``: timer wait number -> periods lost before it; ``controller`` None: ``hil.controller``); returns
    the records and plant record paths.
    The run must complete, or with ``stop`` end in a SafetyStop matching that pattern (after its stop sequence)."""
    cfg = lockstep_config(cfg)
    channel = f"bench-sim-{uuid.uuid4().hex[:8]}"
    clock = FakeClock()
    drive_bus = can.Bus(interface="virtual", channel=channel)
    drive = DriveNode(cfg, drive_bus, clock=clock)
    bus_cfg = BusConfig("virtual", channel)
    loop_bus = LockstepBus(channel, clock, poller(drive), loop_filters(1, cfg.drive.pdo_layout))
    session = DriveSession(cfg, open_bus(bus_cfg, bringup_filters(1)))
    try:
        drive.start()
        with Serving(drive):
            session.bring_up()
        poller(drive)()
        step = build_control_step(cfg, controller or cfg.hil.controller)
        loop = ControlLoop(cfg, loop_bus, step, drive_scaling(cfg), clock=clock)
        if stop is None:
            result = loop.run(FakeTimer(cfg.period, clock, stalls))
            assert result.completed, result.reason
        else:
            with pytest.raises(SafetyStop, match=stop):
                loop.run(FakeTimer(cfg.period, clock, stalls))
        records = out / "records.npz"
        plant = out / "plant.npz"
        loop.records.save(records, {"diverged_at": loop.diverged_at})  # as flexrt run writes it
        drive.save_record(plant)
    finally:
        session.close()
        loop_bus.shutdown()
        drive_bus.shutdown()
    return records, plant


class Lockstep(NamedTuple):
    records: Path  # records.npz
    plant: Path  # plant.npz
    rec: Any  # the records, loaded
    ctl: np.ndarray  # the records' control rows (k >= 0)
    sim: Any  # the offline simulation compared with


def lockstep_equals_sim(cfg: RunConfig, out: Path, periods: int | None = None,
                        controller: str | None = None) -> Lockstep:
    """:func:`run_lockstep`, then its control rows held to the offline simulation bit for bit, link angle and
    torque: the first ``periods`` of them, or (None) all of them against ``hil.duration`` of simulation.
    ``controller`` None: ``hil.controller``."""
    controller = controller or cfg.hil.controller
    records, plant = run_lockstep(cfg, out, controller)
    rec = np.load(records)
    ctl = rec["k"] >= 0
    y, u = rec["y"][ctl], rec["u"][ctl]
    if periods is None:
        sim = simulate(cfg, controller, duration=cfg.hil.duration)
    else:
        assert y.size >= periods
        y, u = y[:periods], u[:periods]
        sim = simulate(cfg, controller, duration=periods * cfg.period)
    np.testing.assert_array_equal(y, sim["y"])
    np.testing.assert_array_equal(u, sim["u"])
    return Lockstep(records, plant, rec, ctl, sim)


def sync_bench(base: RunConfig, duration: float = 1.0, controller: str | None = None, **drive: object) -> RunConfig:
    """``base`` as the lockstep bench runs it: the emulator on its sync clock, a relaxed heartbeat, ``duration`` [s]
    of control without real-time scheduling, ``controller`` the bench's (``hil.controller``; None: the config's);
    ``drive`` updates the drive section."""
    return dataclasses.replace(
        base,
        drive=dataclasses.replace(base.drive, heartbeat_timeout_ms=60000, **drive),
        emulator=dataclasses.replace(base.emulator, clock="sync"),
        hil=dataclasses.replace(base.hil, duration=duration, controller=controller or base.hil.controller),
        realtime=dataclasses.replace(base.realtime, enabled=False),
    )
