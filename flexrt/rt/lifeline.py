"""Children that die with their parent: ``PR_SET_PDEATHSIG``, set in the child between fork and exec, race-free.

:func:`parent_death_preexec` is a ``preexec_fn`` for :class:`subprocess.Popen`. In the forked child it asks the
kernel for ``sig`` (SIGTERM by default: each of flexrt's processes runs its own clean exit path on it) when the
parent dies, by any means, SIGKILL included; the setting survives ``execve``. If the parent was already gone
before the request was in place, ``getppid()`` no longer names it and the child exits at once, before exec.

Contract: the kernel's "parent" is the *thread* that forked, so start such children from a thread that lives as
long as they should (flexrt starts them from the main thread). The preexec function only makes two system calls
and builds no new Python objects beyond their arguments, so it is safe in a parent that has other threads (glibc
keeps malloc usable after fork). Linux only; elsewhere it does nothing.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable

from flexrt.rt.libc import PR_SET_PDEATHSIG, prctl

PARENT_GONE_EXIT = 129  # the child's exit code when its parent died before it could be tied to it


def parent_death_preexec(sig: int = signal.SIGTERM) -> Callable[[], None]:
    """A ``preexec_fn`` tying the child to the calling process (captured now, in the parent); see the module."""
    parent = os.getpid()
    number = int(sig)

    def tie() -> None:
        prctl(PR_SET_PDEATHSIG, number)
        if os.getppid() != parent:  # the parent died between fork and prctl: nobody would signal us
            os._exit(PARENT_GONE_EXIT)

    return tie

