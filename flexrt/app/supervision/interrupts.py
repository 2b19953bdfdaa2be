"""SIGTERM and SIGHUP handled as an interruption, the way Ctrl-C (SIGINT) is: every exit path then runs its clean-up.

``kill PID`` (SIGTERM), or a closed terminal or ssh session (SIGHUP), would otherwise end a process at once,
skipping the stop sequences, the release of the drive and the stopping of child processes that a
:class:`KeyboardInterrupt` runs.

:func:`forwarding_interrupts` is the supervisor's form (``flexrt hil``): the handler itself passes the interruption
on to the children at once (the controller must not wait for the parent's main thread to get round to it: Ctrl-C
to torque 0 within a few milliseconds), then raises once; later signals are passed on but do not interrupt the
clean-up the first one started.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Callable, Iterator

from flexrt.rt.sighandlers import begin_exit, exit_path_scope, handling

TERMINATING = (signal.SIGTERM, signal.SIGHUP)  # handled as SIGINT is
INTERRUPTING = (signal.SIGINT, *TERMINATING)


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised as an interruption (a :class:`KeyboardInterrupt`)."""


def _raise(signum: int) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signal.Signals(signum).name)


def _interrupt(signum: int, frame: object) -> None:
    if begin_exit():  # a repeat is absorbed: the clean-up the first one started runs to its end
        _raise(signum)


@contextlib.contextmanager
def terminate_interrupts() -> Iterator[None]:
    """While inside (main thread only), the first SIGTERM or SIGHUP raises :class:`Terminated` and the later ones
    are absorbed (:func:`flexrt.rt.sighandlers.begin_exit`, a signal the control loop took counts as the first);
    handlers installed inside (the control loop's) take precedence while they are."""
    with exit_path_scope(), handling(_interrupt, TERMINATING):
        yield


@contextlib.contextmanager
def forwarding_interrupts(forward: Callable[[int], None]) -> Iterator[None]:
    """While inside (main thread only), SIGINT, SIGTERM and SIGHUP first call ``forward(signum)`` (from the
    handler: at once, wherever the main thread is), then the first of them raises (:class:`KeyboardInterrupt` or
    :class:`Terminated`); the later ones are only forwarded. ``forward`` must not raise or block."""
    raised = False

    def handler(signum: int, frame: object) -> None:
        nonlocal raised
        forward(signum)
        if not raised:
            raised = True
            _raise(signum)

    with handling(handler, INTERRUPTING):
        yield
