"""A heartbeat for Optuna's journal storage (the default ``study.log``), so that a killed worker's trial is failed.

Optuna's heartbeat (a thread records the running trial's heartbeat every ``heartbeat_interval``;
``optuna.storages.fail_stale_trials`` fails the running trials whose heartbeat is older than ``grace_period`` and
hands each to the stale-trial callback) is built into its RDBStorage only. :class:`HeartbeatJournalStorage` does
the same on the journal: the heartbeat is a trial system attribute (``flexrt:heartbeat``: wall time, where and
which process), written to the journal like any other, from the moment the trial runs; flexrt fails stale trials
before each count (:func:`flexrt.tune.study.counted`: at the start or resume of a worker, and after each trial).
Without it, a worker killed by SIGKILL (or a power cut) left its trial RUNNING forever, and a resumed study
counted it as running and ran one trial too few.

A trial is stale when its heartbeat is older than the grace period (any machine: the time is each machine's wall
clock, so the workers' clocks must agree to well within it), or at once when its process is gone and that
process ran on this kernel in this PID namespace (so that its PID means the same here; a PID since reused by
another process only delays the verdict to the grace period).
"""

from __future__ import annotations

import copy
import os
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from optuna.exceptions import ExperimentalWarning, UpdateFinishedTrialError
from optuna.storages import JournalStorage, RetryHeartbeatStaleTrialCallback
from optuna.trial import FrozenTrial, TrialState

KEY = "flexrt:heartbeat"


def process_space() -> str | None:
    """What makes a PID mean one process: this boot of the kernel and this PID namespace (None: not on Linux)."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        return f"{boot}/{os.stat('/proc/self/ns/pid').st_ino}"
    except OSError:
        return None


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists (of any user) and is not a zombie (dead, not yet reaped by its parent: a
    local worker killed under ``flexrt tune --workers``, until worker 0, its parent, joins it at the end)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        pass
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no /proc (not Linux), or it went just now: the grace period decides
    return state not in ("Z", "X")


class HeartbeatJournalStorage(JournalStorage):
    """Optuna's JournalStorage with a heartbeat (see the module docstring). A trial's owner is recorded when it
    turns RUNNING (in ``ask``, as before), then refreshed every ``heartbeat_interval`` by a daemon thread of this
    process; :meth:`fail_stale_trials` fails the stale ones. Not Optuna's own heartbeat thread: that one starts
    after ``ask`` and is not a daemon, so an interruption landing between the two left the trial RUNNING without
    a heartbeat and the process waiting for the thread at exit."""

    def __init__(self, backend: Any, heartbeat_interval: float, grace_period: float,
                 stale_trial_callback: Callable[[Any, FrozenTrial], None] | None = None) -> None:
        super().__init__(backend)
        if heartbeat_interval <= 0 or grace_period <= heartbeat_interval:
            raise ValueError("need 0 < heartbeat_interval < grace_period")
        self.heartbeat_interval = heartbeat_interval
        self.grace_period = grace_period
        self.stale_trial_callback = stale_trial_callback
        self._space = process_space()
        self._beating: set[int] = set()
        self._beater: threading.Thread | None = None

    def __getstate__(self) -> dict[Any, Any]:
        state = super().__getstate__()  # type: ignore[misc]
        state.pop("_beater", None)
        return state

    def __setstate__(self, state: dict[Any, Any]) -> None:
        super().__setstate__(state)  # type: ignore[misc]
        self._beater = None
        self._beating = set()

    def create_new_trial(self, study_id: int, template_trial: FrozenTrial | None = None) -> int:
        trial_id = super().create_new_trial(study_id, template_trial)
        if template_trial is None or template_trial.state == TrialState.RUNNING:
            self._own(trial_id)
        return trial_id

    def set_trial_state_values(self, trial_id: int, state: TrialState, values: Any = None) -> bool:
        ok = super().set_trial_state_values(trial_id, state, values)
        if ok and state == TrialState.RUNNING:  # a queued trial taken by this process
            self._own(trial_id)
        return ok

    def _own(self, trial_id: int) -> None:
        self.record_heartbeat(trial_id)
        self._beating.add(trial_id)
        if self._beater is None:
            self._beater = threading.Thread(target=self._beat, name="flexrt-heartbeat", daemon=True)
            self._beater.start()

    def _beat(self) -> None:
        while True:
            time.sleep(self.heartbeat_interval)
            for trial_id in list(self._beating):
                try:
                    if self.get_trial(trial_id).state == TrialState.RUNNING:
                        self.record_heartbeat(trial_id)
                        continue
                except Exception:  # noqa: BLE001 - a storage hiccup: the next beat tries again
                    continue
                self._beating.discard(trial_id)

    def record_heartbeat(self, trial_id: int) -> None:
        self.set_trial_system_attr(trial_id, KEY, {"time": time.time(), "space": self._space, "pid": os.getpid()})

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        now = time.time()
        stale = []
        for t in self.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,)):
            beat = t.system_attrs.get(KEY)
            if isinstance(beat, dict):
                last = float(beat.get("time", now))
                gone = self._space is not None and beat.get("space") == self._space and not alive(int(beat["pid"]))
            else:  # made by a version without the heartbeat, or killed in between: timed from its start
                last = t.datetime_start.timestamp() if t.datetime_start is not None else now
                gone = False
            if gone or now - last > self.grace_period:
                stale.append(t._trial_id)
        return stale

    def fail_stale_trials(self, study: Any) -> None:
        """What ``optuna.storages.fail_stale_trials`` does for a storage with Optuna's heartbeat: fail the stale
        running trials of ``study``, then hand each to the stale-trial callback."""
        failed = []
        for trial_id in self._get_stale_trial_ids(study._study_id):
            try:
                if self.set_trial_state_values(trial_id, state=TrialState.FAIL):
                    failed.append(trial_id)
            except UpdateFinishedTrialError:  # another worker failed it just now
                pass
        if self.stale_trial_callback is not None:
            for trial_id in failed:
                self.stale_trial_callback(study, copy.deepcopy(self.get_trial(trial_id)))


class RetryStale:
    """Optuna's ``RetryHeartbeatStaleTrialCallback`` (a stale trial queued again: WAITING, its parameters, its
    system attribute ``failed_trial`` the first try's number, at most ``max_retry`` times), without what the lost try
    recorded of its own run: its heartbeat, which names the dead process (another worker would fail the retry
    as stale in the moment between its start and its first heartbeat), and its constraints (the retry sets its
    own; Optuna ignores a constraint set twice)."""

    def __init__(self, max_retry: int) -> None:
        with warnings.catch_warnings():  # "experimental" since Optuna 2.8
            warnings.simplefilter("ignore", ExperimentalWarning)
            self._retry = RetryHeartbeatStaleTrialCallback(max_retry=max_retry)

    def __call__(self, study: Any, trial: FrozenTrial) -> None:
        t = copy.copy(trial)
        t.system_attrs = {k: v for k, v in trial.system_attrs.items()
                          if k != KEY and k != "constraints" and not k.startswith("constraints:")}
        self._retry(study, t)
