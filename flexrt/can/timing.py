"""Fixed-rate timing: absolute-deadline periodic timers, real-time scheduling and GC control.

:class:`TimerFd` is a periodic CLOCK_MONOTONIC timerfd (ctypes; Python 3.11 has no ``os.timerfd_create``) armed
at an absolute first deadline: ``wait()`` returns the number of expirations since the last wait, so an overrun
shows up as more than one and the skipped periods are counted, never caught up in a burst. :class:`SleepTimer`
does the same with absolute ``clock_nanosleep`` (or ``time.sleep``) where timerfd is unavailable.
Times are seconds on the monotonic clock; both timers keep the deadline grid ``t0 + n * period`` exactly (ns).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Protocol

CLOCK_MONOTONIC = 1
TFD_CLOEXEC = 0o2000000
TFD_TIMER_ABSTIME = 1
TIMER_ABSTIME = 1
PR_SET_TIMERSLACK = 29
RT_PRIORITY = 80  # SCHED_FIFO priority of the control loop

Clock = Callable[[], float]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def _libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None


_LIBC = _libc()


def _ts(ns: int) -> _Timespec:
    return _Timespec(ns // 1_000_000_000, ns % 1_000_000_000)


class PeriodicTimer(Protocol):
    """A periodic timer with absolute deadlines ``t0 + n * period`` [s, monotonic]."""

    period: float
    kind: str

    def start(self, t0: float | None = None) -> None: ...

    def wait(self) -> int:
        """Block until the next deadline; return expirations since the last wait (> 1 = overrun)."""
        ...

    @property
    def deadline(self) -> float:
        """The deadline the last wait() woke for [s]."""
        ...

    def close(self) -> None: ...


class TimerFd:
    """A periodic timerfd on CLOCK_MONOTONIC with an absolute first deadline.

    ``spin`` [s]: the timer fires this much before each deadline and the last stretch is a busy wait on the clock
    (absorbs the platform's wake-up latency at the cost of ``spin / period`` of a CPU; 0 = off).
    """

    kind = "timerfd"

    def __init__(self, period: float, spin: float = 0.0) -> None:
        if _LIBC is None or not hasattr(_LIBC, "timerfd_create"):
            raise OSError("timerfd is not available")
        self.period = period
        self._period_ns = round(period * 1e9)
        fd = _LIBC.timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC)
        if fd < 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_create: {os.strerror(err)}")
        self._fd = fd
        self._t0_ns = 0
        self._n = 0
        self._spin_ns = max(0, round(spin * 1e9))
        if self._spin_ns:
            self.kind = f"timerfd+spin {spin * 1e6:.0f} us"

    def start(self, t0: float | None = None) -> None:
        """Arm with first deadline ``t0`` [s, monotonic] (default: one period from now)."""
        self._t0_ns = time.monotonic_ns() + self._period_ns if t0 is None else round(t0 * 1e9)
        spec = _Itimerspec(_ts(self._period_ns), _ts(self._t0_ns - self._spin_ns))
        if _LIBC.timerfd_settime(self._fd, TFD_TIMER_ABSTIME, ctypes.byref(spec), None) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_settime: {os.strerror(err)}")
        self._n = -1  # the first expiration is deadline 0

    def wait(self) -> int:
        """Expirations since the last wait; on return the clock is inside the returned deadline's period.

        A stall right after the read (a preempted or halted CPU) can carry the wake past the next deadline; that
        period's slot is gone too, so its expiration (pending on the timerfd by then) is taken as well: a cycle
        never starts - and its SYNC never goes out - in a later period than the deadline it reports."""
        total = 0
        period_ns, now = self._period_ns, time.monotonic_ns
        while True:
            expirations = self._read()
            self._n += expirations
            total += expirations
            target = self._t0_ns + self._n * period_ns
            t = now()
            if self._spin_ns:
                while t < target:
                    t = now()
            if t < target + period_ns:
                return total

    def _read(self) -> int:
        return int.from_bytes(os.read(self._fd, 8), "little")

    @property
    def deadline(self) -> float:
        return (self._t0_ns + self._n * self._period_ns) * 1e-9

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class SleepTimer:
    """Absolute sleeps to ``t0 + n * period``; overruns skip whole periods like :class:`TimerFd`.

    ``clock`` and ``sleep_until`` are injectable (tests); by default CLOCK_MONOTONIC and clock_nanosleep
    with TIMER_ABSTIME (time.sleep if libc lacks it).
    """

    kind = "clock_nanosleep"

    def __init__(self, period: float, clock: Clock = time.monotonic,
                 sleep_until: Callable[[float], None] | None = None) -> None:
        self.period = period
        self._clock = clock
        self._sleep_until = sleep_until or _default_sleep_until(clock)
        self._t0 = 0.0
        self._n = -1

    def start(self, t0: float | None = None) -> None:
        self._t0 = self._clock() + self.period if t0 is None else t0
        self._n = -1

    def wait(self) -> int:
        target = self._n + 1
        self._sleep_until(self._t0 + target * self.period)
        late = self._clock() - (self._t0 + target * self.period)
        skipped = int(late // self.period) if late >= self.period else 0
        self._n = target + skipped
        return 1 + skipped

    @property
    def deadline(self) -> float:
        return self._t0 + self._n * self.period

    def close(self) -> None:
        pass


def _default_sleep_until(clock: Clock) -> Callable[[float], None]:
    if clock is time.monotonic and _LIBC is not None and hasattr(_LIBC, "clock_nanosleep"):
        def sleep_until(t: float) -> None:
            ts = _ts(round(t * 1e9))
            while _LIBC.clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == 4:  # EINTR
                pass
        return sleep_until

    def sleep_until_fallback(t: float) -> None:
        dt = t - clock()
        if dt > 0:
            time.sleep(dt)
    return sleep_until_fallback


def make_timer(period: float, spin: float = 0.0) -> PeriodicTimer:
    """A :class:`TimerFd` (with ``spin`` [s] of busy wait before each deadline), else a :class:`SleepTimer`."""
    try:
        return TimerFd(period, spin)
    except OSError:
        return SleepTimer(period)


# ---------------------------------------------------------------------------------------------- process setup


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
    instead of halting. This is what cyclictest and rt-tests do by default. On a VM it matters most: waking a
    halted vCPU is a trip through the hypervisor, tens to hundreds of microseconds, paid by every frame that
    wakes a blocked process. The request lasts while the file is open (closed on exit, whatever the exit path);
    refused (not root, no such file) -> yields None and notes why in ``report``.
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

    The per-CPU form of :func:`cpu_latency`: on a VM a halted vCPU takes a trip through the hypervisor to wake
    (tens to hundreds of microseconds, paid by every frame that wakes a blocked process), while a vCPU that
    never halts counts as fully busy to the host; keeping every vCPU busy invites the host's CPU throttling
    (stalls of ~2 ms every 100 ms, measured here). So only the CPUs that carry the frame hops should poll.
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
