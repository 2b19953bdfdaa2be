"""The bench after its controller died by a signal (flexrt/app/supervision/drivealone.py): it leaves the drive to its
own watchdogs for the reaction time, unless the controller had finished its stop sequence before the signal (its
timing.json written), when the torque is 0 already; and says which in one line. A real killed process each time."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest

from flexrt.app.supervision.drivealone import let_the_drive_react, reaction_time
from flexrt.app.supervision.processes import Child
from tests.support.config import make_config


def _killed(tmp_path: Path) -> Child:
    child = Child("controller", [sys.executable, "-c", "import time; time.sleep(60)"], tmp_path / "c.log").start()
    assert child.proc is not None
    child.proc.send_signal(signal.SIGKILL)
    child.proc.wait(10)
    return child


@pytest.mark.parametrize("stopped", [False, True])
def test_a_killed_controller_leaves_the_drive_alone_unless_it_had_stopped(tmp_path: Path, stopped: bool) -> None:
    cfg = make_config()
    said: list[str] = []
    t0 = time.monotonic()
    let_the_drive_react(_killed(tmp_path), cfg, said.append, stopped=stopped)
    waited = time.monotonic() - t0
    assert len(said) == 1 and "the controller was killed (SIGKILL)" in said[0]
    if stopped:
        assert "after its own stop sequence" in said[0] and waited < reaction_time(cfg)
    else:
        assert "no stop sequence" in said[0] and waited >= reaction_time(cfg)
