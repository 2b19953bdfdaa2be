"""A tuning worker's interruption survives a raise that Python drops: a signal whose KeyboardInterrupt lands in a
``__del__`` (numba's compiler frees LLVM objects that way) is only printed as "Exception ignored"; the worker
remembers it and raises it after the trial."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any

import pytest

from flexrt.tune.study import _interruptible


class _SlowFinaliser:
    def __del__(self) -> None:
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # the signal's handler runs here, between bytecodes of this __del__
            time.sleep(0.01)


def test_an_interruption_raised_inside_a_finaliser_is_not_lost(monkeypatch: pytest.MonkeyPatch) -> None:
    dropped: list[Any] = []
    monkeypatch.setattr(sys, "unraisablehook", dropped.append)  # Python's "Exception ignored in ... __del__"
    with _interruptible() as interruption:
        threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGTERM)).start()
        obj = _SlowFinaliser()
        del obj  # the KeyboardInterrupt the handler raises is dropped by Python here
        assert interruption.requested
        with pytest.raises(KeyboardInterrupt):
            interruption.check()
    assert [type(d.exc_value) for d in dropped] == [KeyboardInterrupt]  # the raise was indeed dropped
