"""Fixed-rate timing: absolute-deadline periodic timers on the monotonic clock.

:class:`TimerFd` is a periodic CLOCK_MONOTONIC timerfd (ctypes; Python 3.11 has no ``os.timerfd_create``) armed
at an absolute first deadline: ``wait()`` returns the number of expirations since the last wait, so an overrun
shows up as more than one and the skipped periods are counted, never caught up in a burst. :class:`SleepTimer`
does the same with absolute ``clock_nanosleep`` (or ``time.sleep``) where timerfd is unavailable.
Times are seconds on the monotonic clock; both timers keep the deadline grid ``t0 + n * period`` exactly (ns).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time
from collections.abc import Callable
from typing import Protocol

from flexrt.rt.libc import LIBC

CLOCK_MONOTONIC = 1
TFD_CLOEXEC = 0o2000000
TFD_TIMER_ABSTIME = 1
TIMER_ABSTIME = 1

Clock = Callable[[], float]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


_LIBC = LIBC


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
