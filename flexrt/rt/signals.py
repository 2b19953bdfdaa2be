"""Signal handlers installed for the time of a ``with`` block, the previous ones restored after."""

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
