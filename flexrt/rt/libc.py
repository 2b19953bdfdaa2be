"""The C library through ctypes (timerfd, clock_nanosleep, prctl); None where it cannot be loaded."""

from __future__ import annotations

import ctypes
import ctypes.util


def _libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None


LIBC = _libc()

PR_SET_PDEATHSIG = 1  # prctl(2): the signal this process gets when the thread that forked it exits
PR_SET_TIMERSLACK = 29  # prctl(2): the calling thread's timer slack [ns]


def prctl(option: int, arg: int) -> bool:
    """prctl(option, arg, 0, 0, 0) for the calling process/thread; False if refused or there is no libc."""
    return LIBC is not None and LIBC.prctl(option, ctypes.c_ulong(arg), 0, 0, 0) == 0
