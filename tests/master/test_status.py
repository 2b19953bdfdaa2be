"""The live status line: at most one line per hil.status_period, with control time, RMS e1, missed and late."""

from __future__ import annotations

import math
import re

from flexrt.master.cycle.status import StatusLine
from tests.support.config import make_config
from tests.support.rig import Rig

LINE = re.compile(r"status: t +([\d.]+) s, RMS e1 +([\d.]+) mrad, missed (\d+), late (\d+)")


def test_a_line_per_period_never_one_per_cycle_and_no_burst_after_a_stall() -> None:
    lines: list[str] = []
    s = StatusLine(1.0, lines.append)
    s.add(0.003)
    s.add(0.004)
    for i in range(3000):  # 3 s of a 1 kHz loop
        s.due(i * 1e-3, i * 1e-3, 0, 0)
    assert len(lines) == 3
    assert math.isclose(s.rms_e1, math.sqrt((0.003**2 + 0.004**2) / 2))
    assert LINE.fullmatch(lines[0]).group(2) == f"{s.rms_e1 * 1e3:.3f}"
    s.due(10.0, 10.0, 0, 0)  # after a 7 s stall: one line, not seven
    s.due(10.001, 10.001, 0, 0)
    assert len(lines) == 4


def test_off_or_nowhere_says_nothing() -> None:
    lines: list[str] = []
    off = StatusLine(0.0, lines.append)
    off.add(1.0)
    off.due(5.0, 5.0, 0, 0)
    nowhere = StatusLine(1.0, None)
    nowhere.add(1.0)
    nowhere.due(5.0, 5.0, 0, 0)
    assert lines == []


def test_the_loop_reports_while_it_runs() -> None:
    lines: list[str] = []
    rig = Rig(make_config(hil={"status_period": 0.1}, supervision={"max_following_error": None}), duration=0.5,
              status=lines.append)
    try:
        assert rig.loop.run(rig.timer).completed
    finally:
        rig.close()
    parsed = [LINE.fullmatch(x) for x in lines]
    assert all(parsed) and 4 <= len(parsed) <= 7  # 0.5 s of control (plus the handshake) at one line per 0.1 s
    times = [float(m.group(1)) for m in parsed]
    assert times == sorted(times) and times[-1] > 0.3
    final = rig.loop.cycle.status.rms_e1 * 1e3  # over the whole run; the last line was up to 0.1 s before its end
    assert 0.0 < float(parsed[-1].group(2)) and abs(float(parsed[-1].group(2)) / final - 1.0) < 0.1


def test_a_broken_pipe_ends_the_status_lines_not_the_run() -> None:
    """The parent that read the lines died (SIGKILL of flexrt hil): the write fails, the lines stop, no raise."""
    def broken(line: str) -> None:
        raise BrokenPipeError(32, "Broken pipe")

    s = StatusLine(1.0, broken)
    s.add(0.001)
    s.due(0.0, 0.0, 0, 0)  # must not raise
    assert s.period == 0.0
    s.due(5.0, 5.0, 0, 0)
