"""A tuning worker's interruption raises only inside the trial's own work, and is never lost: outside it (Optuna's
storage bookkeeping, where a raise once broke ``_run_trial`` in CI) it is remembered and raised after; a
KeyboardInterrupt that lands in a ``__del__`` (numba's compiler frees LLVM objects that way) is only printed as
"Exception ignored" by Python, and the remembered flag raises it after the work."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any

import pytest

from flexrt.tune.workers import _interruptible

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock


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
        with pytest.raises(KeyboardInterrupt), interruption.raising():
            obj = _SlowFinaliser()
            del obj  # the KeyboardInterrupt the handler raises is dropped by Python here
            assert interruption.requested
        # ... and raised when the work ends
    assert [type(d.exc_value) for d in dropped] == [KeyboardInterrupt]  # the raise was indeed dropped


def test_outside_the_trials_work_a_signal_is_remembered_not_raised() -> None:
    with _interruptible() as interruption:
        os.kill(os.getpid(), signal.SIGTERM)
        end = time.monotonic() + 0.5
        while time.monotonic() < end and not interruption.requested:  # Optuna's bookkeeping would run here
            time.sleep(0.01)
        assert interruption.requested  # it came, and nothing was raised into this code
        with pytest.raises(KeyboardInterrupt):
            interruption.check()
        with pytest.raises(KeyboardInterrupt), interruption.raising():  # a trial would not start
            raise AssertionError("the trial's work ran after the interruption")


def test_inside_the_trials_work_a_signal_raises_at_once() -> None:
    with _interruptible() as interruption, pytest.raises(KeyboardInterrupt), interruption.raising():
        os.kill(os.getpid(), signal.SIGTERM)
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            time.sleep(0.01)
        raise AssertionError("the signal did not raise inside the trial's work")
