"""The periodic schedule alone, on an injected clock: absolute grid, skipped periods, duration, ownership."""

from __future__ import annotations

import pytest

from flexrt.bus.periodic import PeriodicTasks


def _run(tasks: PeriodicTasks, until: float, step: float, lateness: float = 0.0) -> list[tuple[float, int, bytes]]:
    """Wake at each deadline (+ ``lateness``, or every ``step`` when idle) until ``until``; (time, owner, frame)."""
    out, now = [], 0.0
    while now < until:
        for owner, frame in tasks.due(now):
            out.append((now, owner, frame))
        nxt = tasks.next_deadline()
        now = (nxt + lateness) if nxt is not None and nxt + lateness > now else now + step
    return out


def test_late_wake_ups_do_not_drift_the_grid() -> None:
    tasks = PeriodicTasks()
    tasks.start(1, 0x80, b"s", 0.01, None, now=0.0)
    sent = _run(tasks, 1.0 - 1e-6, 0.01, lateness=0.003)  # every wake 3 ms late
    assert len(sent) == 100
    # the n-th frame still goes at n * 10 ms + 3 ms, not n * 13 ms
    assert sent[-1][0] == pytest.approx(0.99 + 0.003, abs=1e-9)


def test_a_stall_skips_the_periods_it_missed_without_a_burst() -> None:
    tasks = PeriodicTasks()
    tasks.start(1, 0x80, b"s", 0.01, None, now=0.0)
    assert len(tasks.due(0.0)) == 1
    assert tasks.due(0.0355) == [(1, b"s")]  # 35.5 ms stall: one frame, for grid point 30 ms
    assert tasks.skipped == 2  # 10 and 20 ms
    assert tasks.next_deadline() == pytest.approx(0.04)
    assert tasks.due(0.0399) == []


def test_duration_gives_its_whole_periods_then_ends() -> None:
    tasks = PeriodicTasks()
    tasks.start(1, 0x100, b"a", 0.01, 0.2, now=5.0)
    sent = _run(tasks, 6.0, 0.01)
    assert len(sent) == 20 and len(tasks) == 0


def test_tasks_are_per_owner_and_id_and_end_with_their_owner() -> None:
    tasks = PeriodicTasks()
    tasks.start(1, 0x100, b"a", 0.01, None, now=0.0)
    tasks.start(1, 0x101, b"b", 0.02, None, now=0.0)
    tasks.start(2, 0x100, b"c", 0.01, None, now=0.0)
    tasks.start(1, 0x100, b"A", 0.5, None, now=0.003)  # a running id: new frame, same grid (the stock server's)
    assert sorted(tasks.due(0.0)) == [(1, b"A"), (1, b"b"), (2, b"c")]
    assert tasks.next_deadline() == pytest.approx(0.01)
    assert tasks.stop(2, 0x100) and not tasks.stop(2, 0x100)
    assert tasks.drop_owner(1) == 2 and len(tasks) == 0


@pytest.mark.parametrize("period, duration", [(0.0, None), (1e-6, None), (float("nan"), None), (0.01, -1.0)])
def test_bad_periods_and_durations_are_refused(period: float, duration: float | None) -> None:
    with pytest.raises(ValueError):
        PeriodicTasks().start(1, 0x80, b"", period, duration, now=0.0)
