"""Periodic timers with absolute deadlines: overruns skip whole periods and are counted, never burst."""

from __future__ import annotations

import gc
import os
import time

import pytest

from flexrt.rt.process import RealtimeReport, cpu_latency, enter_realtime, frozen_gc, leave_realtime, polling_idle
from flexrt.rt.timer import SleepTimer, TimerFd, make_timer

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock


def test_timerfd_keeps_the_grid_and_counts_a_stall() -> None:
    T = 0.002
    timer = TimerFd(T)
    try:
        timer.start(time.monotonic() + T)
        exps, lateness = [], []
        for i in range(30):
            if i == 10:
                time.sleep(5.5 * T)  # a stall inside the cycle
            exps.append(timer.wait())
            lateness.append(time.monotonic() - timer.deadline)
        assert exps[10] >= 5  # 5 deadlines passed during the stall (6 if the wake itself was late)
        after = exps[11:]
        assert after.count(1) >= 15 and 0 not in after  # no burst of catch-up wakes afterwards
        assert sorted(lateness)[15] < 0.001 and min(lateness) >= 0.0
        # the deadline grid is exact: t0 + n T
        assert abs((timer.deadline - timer._t0_ns * 1e-9) / T - round((timer.deadline - timer._t0_ns * 1e-9) / T)) \
            < 1e-6
    finally:
        timer.close()


class StallAfterRead(TimerFd):
    """A real timerfd, with a stall of ``stall`` [s] after its ``at``-th read (a preempted or halted vCPU there)."""

    def __init__(self, period: float, at: int, stall: float) -> None:
        super().__init__(period)
        self.at, self.stall, self.reads = at, stall, 0

    def _read(self) -> int:
        n = super()._read()
        self.reads += 1
        if self.reads == self.at:
            time.sleep(self.stall)
        return n


def test_timerfd_stall_after_the_read_moves_the_cycle_to_the_period_it_is_in() -> None:
    """The expiration was read on time, then the process stalled past the next deadline: wait() must not report
    the old deadline (its SYNC would go out a period late, indistinguishable on the bus from the next period's)."""
    T = 0.010
    timer = StallAfterRead(T, at=5, stall=2.4 * T)
    try:
        timer.start(time.monotonic() + T)
        exps, inside = [], []
        for _ in range(12):
            exps.append(timer.wait())
            inside.append(0.0 <= time.monotonic() - timer.deadline < T)
        assert exps[4] >= 3, exps  # its own deadline and the two the stall ran over
        assert sum(exps) - len(exps) >= 2  # the skipped periods are counted
        assert inside.count(True) >= 9, inside  # waits return inside their period (a percentile: VM stalls)
    finally:
        timer.close()


def test_sleep_timer_with_an_injected_clock_skips_periods() -> None:
    now = [10.0]
    slept: list[float] = []

    def sleep_until(t: float) -> None:
        slept.append(t)
        now[0] = max(now[0], t)

    timer = SleepTimer(0.001, clock=lambda: now[0], sleep_until=sleep_until)
    timer.start(10.001)
    assert timer.wait() == 1 and timer.deadline == pytest.approx(10.001)
    now[0] += 0.0035  # the cycle stalled 3.5 periods
    assert timer.wait() == 3  # deadlines 10.002 and 10.003 skipped, woke for 10.004
    assert timer.deadline == pytest.approx(10.004)
    assert timer.wait() == 1 and timer.deadline == pytest.approx(10.005)


def test_make_timer_prefers_timerfd() -> None:
    t = make_timer(0.001)
    try:
        assert t.kind == "timerfd"
    finally:
        t.close()


def test_enter_realtime_falls_back_cleanly() -> None:
    before = os.sched_getscheduler(0)
    rep = enter_realtime(realtime=True, cpu=None)
    try:
        assert rep.scheduler in ("SCHED_FIFO", "normal")
        if rep.scheduler == "normal":
            assert any("SCHED_FIFO" in n for n in rep.notes)
        assert rep.timer_slack_ns == 1
    finally:
        leave_realtime()
    assert os.sched_getscheduler(0) == before == os.SCHED_OTHER


def test_frozen_gc_disables_and_restores() -> None:
    assert gc.isenabled()
    with frozen_gc():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_polling_idle_sets_and_restores_each_cpu_whatever_the_exit(tmp_path) -> None:
    (tmp_path / "cpu0").write_text("0\n")
    (tmp_path / "cpu2").write_text("25\n")
    path = str(tmp_path / "cpu{}")
    said: list[str] = []
    with pytest.raises(RuntimeError), polling_idle([0, 1, 2], said.append, path) as done:
        assert done == [0, 2]  # no CPU 1 here: said, skipped
        assert (tmp_path / "cpu0").read_text() == "n/a" and (tmp_path / "cpu2").read_text() == "n/a"
        raise RuntimeError("the bench failed")
    assert (tmp_path / "cpu0").read_text() == "0" and (tmp_path / "cpu2").read_text() == "25"
    assert len(said) == 1 and "CPU 1 keeps its idle states" in said[0]


def test_cpu_latency_holds_the_request_while_open(tmp_path) -> None:
    f = tmp_path / "cpu_dma_latency"
    f.write_bytes(b"")
    rep = RealtimeReport()
    with cpu_latency(0, rep, str(f)) as granted:
        assert granted == 0 and rep.cpu_latency_us == 0
        assert f.read_bytes() == (0).to_bytes(4, "little")  # the kernel's binary s32 form
    with cpu_latency(None, rep) as granted:
        assert granted is None
    rep = RealtimeReport()
    with cpu_latency(0, rep, str(tmp_path / "missing" / "x")) as granted:
        assert granted is None and rep.cpu_latency_us is None
    assert rep.notes and "CPU latency request refused" in rep.notes[0]
