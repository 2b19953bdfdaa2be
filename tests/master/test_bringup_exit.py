"""Every exit path leaves the drive safe: its heartbeat consumer 0x1016 disarmed and NMT pre-operational.

``flexrt run``'s :func:`~flexrt.app.run.execute` against the real emulated drive served in a thread on the virtual
bus (wall clock, 100 Hz), with a heartbeat consumer short enough (100 ms) that an armed one fires between two runs,
and the drive set to fault on a lost connection (0x6007 = 1), as Elmo's and maxon's drives do: a completed run, a
watchdog stop, a bring-up failure, SIGINT / SIGTERM in the loop and SIGTERM during bring-up. Two runs back to back
both succeed; without the exit path's disarm the second one fails (the control that the test can fail).
"""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

import flexrt.app.run as run_module
from emulator.drive import DriveNode
from emulator.nmt import NmtState
from flexrt.app.run import execute
from flexrt.config import BusConfig, RunConfig
from flexrt.errors import BringUpError, SafetyStop
from flexrt.master.bringup.release import release_drive
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c
from tests.support.config import make_config
from tests.support.drive import Serving
from tests.support.pd import PdStep

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

CONSUMER_MS = 100  # the drive's watch on the master heartbeat
GAP = 0.4  # [s] between runs: an armed consumer fires in it


# at 100 Hz (slow enough for a drive served by a thread in real time) the filter and observer within Nyquist
SLOW_CONTROLLER = {"c": {"kind": "cfb_paper", "filter": {"wn": 250.0}, "observer": {"design": {"radius": 100.0}}}}


def exit_config(**drive: Any) -> RunConfig:
    return make_config(100.0, drive={"heartbeat_ms": 20, "heartbeat_timeout_ms": CONSUMER_MS,
                                     "abort_connection_option": c.ABORT_FAULT, **drive},
                       hil={"duration": 0.3}, supervision={"max_following_error": None, "bootup_timeout": 1.0},
                       controllers=SLOW_CONTROLLER)


class Drive:
    """The emulated drive on a fresh virtual channel, served in real time by a thread."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.channel = f"exit-{uuid.uuid4().hex[:8]}"
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.node = DriveNode(cfg, self.bus, clock_mode="wall")
        self.node.start()
        self.serving = Serving(self.node).__enter__()

    def run(self, out: Path, cfg: RunConfig | None = None) -> run_module.RunOutcome:
        return execute(cfg or self.cfg, out, bus_cfg=BusConfig("virtual", self.channel),
                       step_factory=lambda c_, n: PdStep(c_))

    def settle(self) -> None:
        """Give the drive's thread time to act on what the master sent last."""
        time.sleep(0.05)

    def assert_safe(self) -> None:
        """Consumer disarmed, NMT pre-operational, and no watchdog fired since the loop stopped."""
        self.settle()
        assert self.node.objs.stored(cia301.OD_CONSUMER_HEARTBEAT, 1) == 0 and self.node.consumer.cob_id is None
        assert self.node.nmt.state is NmtState.PRE_OPERATIONAL
        time.sleep(GAP)
        assert self.node.counters.watchdog_events == 0 and self.node.state is not c.DriveState.FAULT

    def close(self) -> None:
        self.serving.__exit__(None, None, None)
        self.bus.shutdown()


@pytest.fixture
def drive() -> Iterator[Drive]:
    d = Drive(exit_config())
    yield d
    d.close()


def test_two_runs_back_to_back_both_succeed(drive: Drive, tmp_path: Path) -> None:
    for i in range(2):
        outcome = drive.run(tmp_path / f"run{i}")
        # the drive's own counters say which of its watchdogs fired, if one did (CI saw run 0 find the drive in
        # fault at enabling once, with the host loaded by other work)
        assert outcome.error is None and outcome.result.completed, (outcome.error, drive.node.counters)
        # bring-up skips nothing on the emulator's own dictionary: no note of the run about it
        assert not [n for n in outcome.notes if n.startswith("drive: ")], outcome.notes
        drive.assert_safe()  # includes GAP: an armed consumer would have faulted the drive by now


def test_without_the_exit_disarm_the_second_run_fails(drive: Drive, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """The control: with the exit path's disarm skipped, the drive faults on heartbeat loss after the first run
    and the next bring-up finds it in Fault."""
    monkeypatch.setattr(run_module, "release_drive", lambda *a, **k: None)
    first = drive.run(tmp_path / "run0")
    assert first.error is None and first.result.completed
    time.sleep(GAP)
    assert drive.node.counters.watchdog_events == 1 and drive.node.state is c.DriveState.FAULT
    second = drive.run(tmp_path / "run1")
    assert isinstance(second.error, BringUpError) and "the drive is in Fault" in str(second.error)


def test_a_watchdog_stop_leaves_the_drive_disarmed(drive: Drive, tmp_path: Path) -> None:
    """The drive faults during the run (EMCY 0x2220): the loop's fault watchdog stops it; the exit path disarms."""
    node, tick = drive.node, drive.node.tick
    enabled_at: list[int] = []

    def faulting_tick(now: float) -> None:  # in the drive's own thread, 10 SYNCs into operation enabled (in
        # control for the loop, whose enabler sees the state one cycle later, however long enabling took)
        if node.state is c.DriveState.OPERATION_ENABLED:
            if not enabled_at:
                enabled_at.append(node.counters.syncs)
            if node.counters.syncs == enabled_at[0] + 10:
                node.raise_fault(cia301.EMCY_OVERCURRENT)
        tick(now)

    node.tick = faulting_tick  # type: ignore[method-assign]
    outcome = drive.run(tmp_path)
    assert isinstance(outcome.error, SafetyStop), outcome.error
    node.tick = tick  # type: ignore[method-assign]
    drive.settle()
    assert node.objs.stored(cia301.OD_CONSUMER_HEARTBEAT, 1) == 0 and node.nmt.state is NmtState.PRE_OPERATIONAL
    time.sleep(GAP)
    assert node.counters.watchdog_events == 0


def test_a_bringup_failure_after_arming_leaves_the_drive_disarmed(tmp_path: Path) -> None:
    """Bring-up fails after 0x1016 was armed (its rated torque check): the session disarms before closing."""
    d = Drive(exit_config(rated_torque_mNm=2000))
    try:
        outcome = d.run(tmp_path, exit_config(rated_torque_mNm=1000))
        assert isinstance(outcome.error, BringUpError) and "rated torque 2000 mN m" in str(outcome.error)
        d.assert_safe()
    finally:
        d.close()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_in_the_loop_stops_safely_and_disarms(drive: Drive, tmp_path: Path, signum: int) -> None:
    cfg = dataclasses.replace(drive.cfg, hil=dataclasses.replace(drive.cfg.hil, duration=5.0))
    timer = threading.Timer(0.8, os.kill, (os.getpid(), signum))
    timer.start()
    try:
        outcome = drive.run(tmp_path, cfg)
    finally:
        timer.cancel()
    assert outcome.error is None and outcome.result.signal == signum
    drive.assert_safe()


def test_sigterm_during_bringup_interrupts_and_disarms(drive: Drive, tmp_path: Path) -> None:
    """SIGTERM while bring-up waits for the drive (after 0x1016 is armed): an interruption, and the drive left
    disarmed and pre-operational before it propagates."""
    sent = {"done": False}

    def on_read(index: int, subindex: int, od: object) -> None:
        if (index, subindex) == (c.OD_MODES_DISPLAY, 0) and not sent["done"]:
            sent["done"] = True
            os.kill(os.getpid(), signal.SIGTERM)

    drive.node.objs._read_callbacks.insert(0, on_read)  # canopen's LocalNode: called first
    with pytest.raises(KeyboardInterrupt):
        drive.run(tmp_path)
    assert sent["done"] and (tmp_path / "timing.json").exists()
    drive.assert_safe()


def test_the_exit_disarm_never_hangs_nor_raises() -> None:
    """A bus that never opens, one that fails, one where nobody answers: a one-line reason within the bound."""
    t0 = time.monotonic()
    assert release_drive(lambda: time.sleep(5) or None, 1, 0x7F, 1, 0.1, 0.3) == "no answer within 0.3 s"
    assert time.monotonic() - t0 < 1.0

    def failing() -> can.BusABC:
        raise can.CanError("interface down")

    assert release_drive(failing, 1, 0x7F, 1, 0.1, 1.0) == "CanError: interface down"
    channel = f"exit-silent-{uuid.uuid4().hex[:6]}"
    t0 = time.monotonic()
    problem = release_drive(lambda: can.Bus(interface="virtual", channel=channel), 1, 0x7F, 1, 0.1, 2.0)
    assert problem is not None and problem.startswith("SdoCommunicationError") and time.monotonic() - t0 < 1.0


def test_a_failed_disarm_is_a_note_and_never_the_runs_error(drive: Drive, tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(run_module, "release_drive", lambda *a, **k: "CanError: bus off")
    outcome = drive.run(tmp_path)
    assert outcome.error is None and outcome.result.completed
    assert "drive: 0x1016:1 (heartbeat consumer) not disarmed at exit (CanError: bus off): the drive may fault on " \
           "heartbeat loss" in outcome.notes
