"""A heartbeat for Optuna's journal storage (the default ``study.log``), so that a killed worker's trial is failed.

Optuna's heartbeat (``optuna.storages.BaseHeartbeat``: a thread records the running trial's heartbeat every
``heartbeat_interval``; before each new trial, and in :func:`flexrt.tune.study.open_study`,
``optuna.storages.fail_stale_trials`` fails the running trials whose heartbeat is older than ``grace_period`` and
hands each to the stale-trial callback) is built into its RDBStorage only. :class:`HeartbeatJournalStorage` is
the same protocol on the journal: the heartbeat is a trial system attribute (``flexrt:heartbeat``: wall time,
where and which process), written to the journal like any other. Without it, a worker killed by SIGKILL (or a
power cut) left its trial RUNNING forever, and a resumed study counted it as running and ran one trial too few.

A trial is stale when its heartbeat is older than the grace period (any machine: the time is each machine's wall
clock, so the workers' clocks must agree to well within it), or at once when its process is gone and that
process ran on this kernel in this PID namespace (so that its PID means the same here; a PID since reused by
another process only delays the verdict to the grace period).
"""

from __future__ import annotations

import copy
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from optuna.exceptions import ExperimentalWarning
from optuna.storages import JournalStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages._heartbeat import BaseHeartbeat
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


class HeartbeatJournalStorage(JournalStorage, BaseHeartbeat):
    """Optuna's JournalStorage with the heartbeat protocol of its RDBStorage (see the module docstring)."""

    def __init__(self, backend: Any, heartbeat_interval: float, grace_period: float,
                 stale_trial_callback: Callable[[Any, FrozenTrial], None] | None = None) -> None:
        super().__init__(backend)
        if heartbeat_interval <= 0 or grace_period <= heartbeat_interval:
            raise ValueError("need 0 < heartbeat_interval < grace_period")
        self.heartbeat_interval = heartbeat_interval
        self.grace_period = grace_period
        self.stale_trial_callback = stale_trial_callback
        self._space = process_space()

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
            else:  # killed before its first heartbeat: timed from its start
                last = t.datetime_start.timestamp() if t.datetime_start is not None else now
                gone = False
            if gone or now - last > self.grace_period:
                stale.append(t._trial_id)
        return stale

    def get_heartbeat_interval(self) -> int | None:
        return self.heartbeat_interval  # type: ignore[return-value]  # a float is as good to Optuna's thread

    def get_heartbeat_stale_trial_callback(self) -> Callable[[Any, FrozenTrial], None] | None:
        return self.stale_trial_callback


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
