"""Real-time process set-up: scheduler and CPU affinity, timer slack, PM QoS (CPU latency, polling idle), gc."""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

from flexrt.rt.libc import LIBC as _LIBC

PR_SET_TIMERSLACK = 29
RT_PRIORITY = 80  # SCHED_FIFO priority of the control loop

@dataclass
class RealtimeReport:
    """What :func:`enter_realtime` achieved."""

    scheduler: str = "normal"  # "SCHED_FIFO" or "normal"
    priority: int = 0
    cpu: int | None = None
    timer_slack_ns: int | None = None
    cpu_latency_us: int | None = None  # the PM QoS request held (cpu_latency), None: none
    notes: list[str] = field(default_factory=list)


def set_timer_slack(ns: int = 1) -> bool:
    """prctl(PR_SET_TIMERSLACK, ns) for the calling thread; False if refused."""
    return _LIBC is not None and _LIBC.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0


def enter_realtime(realtime: bool = True, cpu: int | None = None, priority: int = RT_PRIORITY) -> RealtimeReport:
    """Timer slack 1 ns, optional CPU pinning, SCHED_FIFO when asked and permitted (clean fallback, noted)."""
    rep = RealtimeReport()
    if set_timer_slack(1):
        rep.timer_slack_ns = 1
    else:
        rep.notes.append("PR_SET_TIMERSLACK refused")
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            rep.cpu = cpu
        except (OSError, ValueError) as e:
            rep.notes.append(f"CPU pinning to {cpu} refused ({e})")
    if realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            rep.scheduler, rep.priority = "SCHED_FIFO", priority
        except (OSError, AttributeError) as e:
            rep.notes.append(f"SCHED_FIFO refused ({e}); running under the normal scheduler")
    return rep


CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


@contextlib.contextmanager
def cpu_latency(max_us: int | None, report: RealtimeReport | None = None,
                path: str = CPU_DMA_LATENCY) -> Iterator[int | None]:
    """Hold a PM QoS CPU latency request of ``max_us`` [us] (None: none) while the block runs.

    The kernel then keeps every CPU out of idle states whose exit latency exceeds it: with 0, idle CPUs poll
    instead of halting, as cyclictest does by default. The request lasts while the file is open (closed on exit,
    whatever the exit path); refused (not root, no such file) -> yields None and notes why in ``report``.
    """
    if max_us is None:
        yield None
        return
    fd = -1
    granted: int | None = max_us
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
        os.write(fd, max_us.to_bytes(4, "little", signed=True))
    except OSError as e:
        granted = None
        if report is not None:
            report.notes.append(f"CPU latency request refused ({path}: {e.strerror or e})")
    if report is not None:
        report.cpu_latency_us = granted
    try:
        yield granted
    finally:
        if fd >= 0:
            os.close(fd)


CPU_RESUME_LATENCY = "/sys/devices/system/cpu/cpu{}/power/pm_qos_resume_latency_us"
NO_IDLE = "n/a"  # this file's word for "no resume latency tolerated": the CPU idles by polling


@contextlib.contextmanager
def polling_idle(cpus: Sequence[int], say: Callable[[str], None] = print,
                 path: str = CPU_RESUME_LATENCY) -> Iterator[list[int]]:
    """While the block runs, ``cpus`` idle by polling instead of halting (their PM QoS resume latency set to
    "n/a"); each CPU's previous setting is restored on the way out, whatever the exit path. Yields the CPUs
    actually set; a refusal (not root, no such CPU) is said and skipped.

    The per-CPU form of :func:`cpu_latency`, for the CPUs that carry the frame hops only (docs/design.md,
    "On the bus", says why not all of them).
    """
    done: list[tuple[int, str]] = []
    try:
        for cpu in cpus:
            f = path.format(cpu)
            try:
                with open(f) as fh:
                    before = fh.read().strip()
                with open(f, "w") as fh:
                    fh.write(NO_IDLE)
            except OSError as e:
                say(f"note: CPU {cpu} keeps its idle states ({f}: {e.strerror or e})")
                continue
            done.append((cpu, before))
        yield [cpu for cpu, _ in done]
    finally:
        for cpu, before in reversed(done):
            with contextlib.suppress(OSError), open(path.format(cpu), "w") as fh:
                fh.write(before)


def leave_realtime() -> None:
    """Back to SCHED_OTHER (for the stop sequence and file writing)."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def frozen_gc() -> Iterator[None]:
    """gc.freeze() what start-up allocated, and no collections during the cycle; restored afterwards."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()
