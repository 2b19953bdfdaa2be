"""SIGTERM handled as an interruption, the way Ctrl-C (SIGINT) is: every exit path then runs its clean-up.

``kill PID`` (SIGTERM) would otherwise end a process at once, skipping the stop sequences, the release of the
drive and the stopping of child processes that a :class:`KeyboardInterrupt` runs.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interruption (a :class:`KeyboardInterrupt`)."""


@contextlib.contextmanager
def terminate_interrupts() -> Iterator[None]:
    """While inside (main thread only), SIGTERM raises :class:`Terminated`; handlers installed inside (the control
    loop's) take precedence while they are."""
    def handler(signum: int, frame: object) -> None:
        raise Terminated(signal.Signals(signum).name)

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
