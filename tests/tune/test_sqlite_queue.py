"""Two processes popping one SQLite study's queue of enqueued trials (what ``flexrt tune`` workers do with the start
points): no trial is taken by both. Python's sqlite3 runs a transaction's first SELECT outside it, so without
``BEGIN IMMEDIATE`` (:func:`flexrt.tune.storage._serialised`) both read a trial as WAITING and both take it: this
test failed 3 of 3 without it (a trial taken twice, or a worker dying on "Cannot tell a COMPLETE trial", as one
did in CI)."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

QUEUED, ASKS = 150, 100  # enqueued trials; asks per worker (more than half: the two must meet on the queue)


def _worker(url: str, out: multiprocessing.Queue) -> None:
    import optuna

    from flexrt.tune.storage import open_storage

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    study = optuna.load_study(study_name="q", storage=open_storage(url))
    taken = []
    for _ in range(ASKS):
        trial = study.ask()
        taken.append(trial.number)
        study.tell(trial, [0.0, 0.0])
    out.put(taken)


def test_two_processes_never_take_the_same_queued_trial(tmp_path: Path) -> None:
    import optuna

    from flexrt.tune.storage import open_storage

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    url = f"sqlite:///{tmp_path / 'q.db'}"
    study = optuna.create_study(study_name="q", storage=open_storage(url), directions=["minimize", "minimize"])
    for i in range(QUEUED):
        study.enqueue_trial({"x": float(i)})
    ctx = multiprocessing.get_context("spawn")
    out = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(url, out)) for _ in range(2)]
    for p in procs:
        p.start()
    try:
        a, b = (set(out.get(timeout=120)) for _ in procs)
    finally:
        for p in procs:
            p.join(timeout=30)
    assert len(a) == len(b) == ASKS and not a & b, sorted(a & b)
    assert all(t.state.name == "COMPLETE" for t in optuna.load_study(study_name="q", storage=open_storage(url)).trials)
