"""Signal handlers installed for the time of a ``with`` block, the previous ones restored after; and the exit path.

The exit path: the first interrupting signal starts a process's clean exit (stop sequence, release of the drive,
the records written); a repeat must not cut it short. Repeats are real: ``PR_SET_PDEATHSIG`` fires once for every
thread of a dying multi-threaded parent (each exit reparents the child to a sibling thread), so a controller whose
``flexrt hil`` was SIGKILLed gets a SIGTERM per thread of it, milliseconds apart (seen with strace: 4 from one
parent pid). Inside :func:`exit_path_scope` (the outermost one holds the state), :func:`begin_exit` says whether a
signal is the first.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable, Iterator


@contextlib.contextmanager
def handling(handler: Callable[[int, object], None], signals: tuple[int, ...]) -> Iterator[None]:
    """While inside, ``handler`` handles ``signals`` (main thread only: elsewhere the defaults stay)."""
    previous: dict[int, object] = {}
    try:
        for s in signals:
            previous[s] = signal.signal(s, handler)
    except ValueError:  # not the main thread: leave the defaults
        pass
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)  # type: ignore[arg-type]


_scopes = 0  # exit_path_scope nesting depth
_begun = False  # an interrupting signal started the exit path in the current outermost scope


@contextlib.contextmanager
def exit_path_scope() -> Iterator[None]:
    """While inside, the first :func:`begin_exit` begins the exit path and later ones are repeats; the outermost
    scope's end forgets it (a process that runs again, as the tests do, starts afresh)."""
    global _scopes, _begun
    _scopes += 1
    try:
        yield
    finally:
        _scopes -= 1
        if _scopes == 0:
            _begun = False


def begin_exit() -> bool:
    """An interrupting signal arrived: True if it is the first (act on it), False for a repeat (absorb it). Outside
    any :func:`exit_path_scope` every signal is a first."""
    global _begun
    if _scopes == 0:
        return True
    first, _begun = not _begun, True
    return first
