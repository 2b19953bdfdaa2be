"""A worker that dies without a word (SIGKILL) leaves its trial RUNNING in the study; the storage's heartbeat fails
it when the study is resumed, and queues its design again, so that the resumed study counts right."""

from __future__ import annotations

import os
import signal
import subprocess
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
import pytest

from flexrt.tune import liveness
from flexrt.tune.liveness import KEY, HeartbeatJournalStorage
from tests.tune.conftest import trials_of, tune_cmd, tune_here

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

STUDY = "default-design_a"


def _states(log: Path) -> dict[int, Any]:
    return {t.number: t for t in trials_of(str(log), STUDY)}


def _kill_mid_trial(proc: Any, log: Path, timeout: float = 90.0, owner: int | None = None) -> Any:
    """SIGKILL ``proc`` while a trial of it (of process ``owner``, default any) runs, with its first heartbeat
    written, and after one trial completed: the worker is frozen (SIGSTOP) to look at the study, and killed only
    if it is in such a trial and not holding the journal's lock; otherwise it runs on and the next look comes.
    Returns the killed trial."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(0.2)
        if not log.is_file():
            continue
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            trials = _states(log).values()
            running = [t for t in trials if t.state.name == "RUNNING" and KEY in t.system_attrs
                       and owner in (None, t.system_attrs[KEY]["pid"])]
            if running and any(t.state.name == "COMPLETE" for t in trials) and not Path(f"{log}.lock").exists():
                proc.kill()
                proc.wait(timeout=30)
                return running[0]
        finally:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGCONT)
    raise AssertionError(f"no trial of the worker was seen running within {timeout:g} s")


def test_a_sigkilled_workers_trial_ends_failed_and_its_design_is_run_again_on_resume(
        tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    log = out / "study.log"
    proc = subprocess.Popen(tune_cmd(tiny_config, "--trials", "1000", "--out", str(out)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        killed = _kill_mid_trial(proc, log)
    finally:  # never a worker left behind, whatever failed
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    before = _states(log)
    assert [n for n, t in before.items() if t.state.name == "RUNNING"] == [killed.number]  # as the kill left it
    done = sum(t.state.name == "COMPLETE" for t in before.values())

    code, _, err = tune_here(tiny_config, "--trials", str(done + 2), "--out", str(out))
    assert code == 0, err
    after = _states(log)
    assert after[killed.number].state.name == "FAIL"
    assert not [t for t in after.values() if t.state.name == "RUNNING"]
    assert sum(t.state.name == "COMPLETE" for t in after.values()) == done + 2  # the resumed count was right
    again = [t for t in after.values() if t.system_attrs.get("failed_trial") == killed.number]
    assert len(again) == 1 and again[0].state.name == "COMPLETE"
    assert all(again[0].params[k] == v for k, v in killed.params.items())  # the lost design, run again
    assert again[0].system_attrs[KEY]["pid"] == os.getpid()  # its own heartbeat, not the dead worker's


@pytest.fixture
def running_trial(tmp_path: Path) -> tuple[HeartbeatJournalStorage, Any]:
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = HeartbeatJournalStorage(JournalFileBackend(str(tmp_path / "s.log")), 1.0, 5.0)
    study = optuna.create_study(storage=storage)
    with warnings.catch_warnings():  # "Heartbeat of storage is supposed to be used with Study.optimize"
        warnings.simplefilter("ignore", UserWarning)
        return storage, study.ask()


@pytest.mark.parametrize(("age", "space", "pid", "stale"), [
    (0.0, "here", "self", False),  # this process, beating
    (0.0, "here", "dead", True),  # a process of this machine that is gone: at once
    (0.0, "elsewhere", "dead", False),  # another machine's PID means nothing here: the grace period decides
    (10.0, "elsewhere", "self", True),  # silent for longer than the grace period
    (10.0, "here", "self", True),  # a live PID (reused since, or hung) does not save a silent trial
])
def test_a_trial_is_stale_when_its_process_is_gone_here_or_silent_past_the_grace_period(
        running_trial: tuple[HeartbeatJournalStorage, Any], age: float, space: str, pid: str, stale: bool) -> None:
    storage, trial = running_trial
    gone = _dead_pid()
    beat = {"time": time.time() - age, "space": liveness.process_space() if space == "here" else "another/1",
            "pid": os.getpid() if pid == "self" else gone}
    storage.set_trial_system_attr(trial._trial_id, KEY, beat)
    assert storage._get_stale_trial_ids(trial.study._study_id) == ([trial._trial_id] if stale else [])


def test_the_heartbeat_thread_records_this_process(running_trial: tuple[HeartbeatJournalStorage, Any]) -> None:
    storage, trial = running_trial
    storage.record_heartbeat(trial._trial_id)
    beat = storage.get_trial(trial._trial_id).system_attrs[KEY]
    assert beat["pid"] == os.getpid() and beat["space"] == liveness.process_space()
    assert abs(beat["time"] - time.time()) < 60
    assert storage._get_stale_trial_ids(trial.study._study_id) == []


def _dead_pid() -> int:
    p = subprocess.Popen(["true"])  # noqa: S607
    p.wait()
    assert not liveness.alive(p.pid)
    return p.pid


def _spawned_worker(parent: int, timeout: float = 60.0) -> int:
    """The pid of the worker process ``flexrt tune --workers 2`` (pid ``parent``) spawned (not its resource
    tracker)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for task in Path(f"/proc/{parent}/task").glob("*"):
            for pid in (task / "children").read_text().split():
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
                if "spawn_main" in cmd and "resource_tracker" not in cmd:
                    return int(pid)
        time.sleep(0.2)
    raise AssertionError("no worker process")


def test_a_local_worker_sigkilled_mid_trial_leaves_the_others_to_finish_the_study(
        tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    log = out / "study.log"
    trials = 40  # enough that the worker is still in the study when it is looked at on a busy host (with 14, CI
    # once saw it finish its share before the first look: no process to kill)
    proc = subprocess.Popen(tune_cmd(tiny_config, "--trials", str(trials), "--workers", "2", "--out", str(out)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        child = _spawned_worker(proc.pid)
        killed = _kill_mid_trial(_Pid(child), log, owner=child)
        _, err = proc.communicate(timeout=120)  # the parent does not wait for the dead worker's result forever
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "flexrt tune: a worker died (signal 9); the others ran on" in err
    after = _states(log)
    assert after[killed.number].state.name == "FAIL"
    assert not [t for t in after.values() if t.state.name == "RUNNING"]
    assert sum(t.state.name == "COMPLETE" for t in after.values()) >= trials  # the study counted right
    assert [t.system_attrs.get("failed_trial") for t in after.values()].count(killed.number) == 1  # queued again


class _Pid:
    """A process known by its pid alone (not this process's child), for :func:`_kill_mid_trial`."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self._gone = False

    def poll(self) -> int | None:
        return 0 if self._gone else None

    def kill(self) -> None:
        os.kill(self.pid, signal.SIGKILL)
        self._gone = True

    def wait(self, timeout: float | None = None) -> None:
        deadline = time.monotonic() + (timeout or 30.0)
        while liveness.alive(self.pid) and time.monotonic() < deadline:  # (a zombie counts as gone)
            time.sleep(0.05)


def test_a_zombie_is_not_alive() -> None:
    p = subprocess.Popen(["true"])  # noqa: S607
    deadline = time.monotonic() + 10
    while Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":  # exited, not yet reaped
        assert time.monotonic() < deadline
        time.sleep(0.01)
    try:
        assert not liveness.alive(p.pid)
        assert liveness.alive(os.getpid())
    finally:
        p.wait()
