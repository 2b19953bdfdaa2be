"""Real-time process set-up: scheduler and CPU affinity, timer slack, PM QoS (CPU latency, polling idle), gc."""

from __future__ import annotations

import contextlib
import gc
import os
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from flexrt.rt.libc import PR_SET_TIMERSLACK, prctl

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
    return prctl(PR_SET_TIMERSLACK, ns)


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
GUARD_TIMEOUT = 10.0  # [s] for the guard process to report, and to restore at the end


@contextlib.contextmanager
def polling_idle(cpus: Sequence[int], say: Callable[[str], None] = print,
                 path: str = CPU_RESUME_LATENCY) -> Iterator[list[int]]:
    """While the block runs, ``cpus`` idle by polling instead of halting (their PM QoS resume latency set to
    "n/a"); each CPU's value found at start is put back on the way out, on every exit path, including the
    caller's death by SIGKILL. Yields the CPUs actually set; a refusal (not root, no such CPU) is said and skipped.

    The setting is owned by a guard process (:mod:`flexrt.rt.pollguard`) that sets it and restores it when the
    pipe from this process closes, at the end of the block or when this process dies. The per-CPU form of
    :func:`cpu_latency`, for the CPUs that carry the frame hops only (docs/design.md, "On the bus", says why
    not all of them).
    """
    if not cpus:
        yield []
        return
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=root + (os.pathsep + os.environ["PYTHONPATH"]
                                              if os.environ.get("PYTHONPATH") else ""))
    try:
        guard = subprocess.Popen([sys.executable, "-m", "flexrt.rt.pollguard", path, *map(str, cpus)],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
                                 start_new_session=True)
    except OSError as e:
        say(f"note: CPUs {list(cpus)} keep their idle states (guard process: {e.strerror or e})")
        yield []
        return
    assert guard.stdin is not None and guard.stdout is not None
    try:
        done = []
        for line in guard.stdout:
            word, _, rest = line.strip().partition(" ")
            if word == "set":
                done.append(int(rest))
            elif word == "refused":
                cpu, _, why = rest.partition(" ")
                say(f"note: CPU {cpu} keeps its idle states ({why})")
            elif word == "ready":
                break
        yield done
    finally:
        guard.stdin.close()
        try:
            guard.wait(GUARD_TIMEOUT)
        except subprocess.TimeoutExpired:
            say("note: the PM QoS guard did not confirm the restore")
        guard.stdout.close()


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
