"""The study's workers: processes that each run trials into the one study (:func:`work`), started and collected by
:func:`run_workers`. SIGINT or SIGTERM marks a worker's running trial failed, so that re-running the same command
resumes at the same count."""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from flexrt.errors import FlexrtError
from flexrt.rt.sighandlers import handling
from flexrt.tune import space
from flexrt.tune.objective import asked_margins, evaluate
from flexrt.tune.study import Job, StudyError, counted, open_study

READY_TIMEOUT = 120.0  # [s] the longest the first trial waits for the other local workers to open the study


class _Interruption:
    """Whether SIGINT or SIGTERM came, and whether it may raise where it lands (see :func:`_interruptible`)."""

    requested = False
    armed = False

    def check(self) -> None:
        """Raise the interruption now if it came and was not raised (or its raise was lost)."""
        if self.requested:
            raise KeyboardInterrupt

    @contextmanager
    def raising(self) -> Iterator[None]:
        """Inside: the signal raises KeyboardInterrupt at once (our own trial code, which Optuna wraps)."""
        self.check()
        self.armed = True
        try:
            yield
        finally:
            self.armed = False
        self.check()


@contextmanager
def _interruptible() -> Iterator[_Interruption]:
    """SIGINT and SIGTERM end the study as Ctrl-C does, with the running trial marked failed.

    The signal raises KeyboardInterrupt only inside :meth:`_Interruption.raising`, which covers the objective's
    own work: Optuna catches a raise from the objective and marks the trial failed. Landing anywhere else in
    Optuna's bookkeeping, a raise breaks it (CI once had ``UnboundLocalError: updated_state`` in ``_run_trial``
    from a SIGTERM during the journal's fsync), so there the signal is only remembered: the study stops after
    that trial and the interruption is raised then. A raise is also lost when it lands in a ``__del__`` (Python
    only prints "Exception ignored"; numba's compiler frees its LLVM objects that way), and that case too is
    caught by the remembered flag, checked when the objective's work ends."""
    flag = _Interruption()

    def handler(signum: int, frame: Any) -> None:
        flag.requested = True
        if flag.armed:
            flag.armed = False  # one raise; a repeat signal during the unwinding only stays remembered
            raise KeyboardInterrupt

    with handling(handler, (signal.SIGINT, signal.SIGTERM)):
        yield flag


def work(job: Job, create: bool = True, ready: Callable[[], None] | None = None) -> int:
    """Run trials until the study holds ``job.target`` counted trials; returns how many this worker ran.
    ``ready``: called once the study is open, before the first trial."""
    study = open_study(job, create)
    if ready is not None:
        ready()
    cfg, name, tune = job.cfg, job.controller, job.cfg.tune
    cc = cfg.controllers[name]
    label = f"{socket.gethostname()}:{os.getpid()}"
    ran = 0

    def objective(trial: Any) -> tuple[float, float]:
        nonlocal ran
        params = space.suggest(trial, tune, cc, cfg.sensing.delay_periods, math.pi * cfg.rate_hz)
        t0 = time.perf_counter()
        with interruption.raising():  # the trial's work; Optuna's storage writes around it are never cut
            ev = evaluate(space.apply(cfg, name, params), name, tune.spread, tune.max_radius, tune.duration,
                          job.threads)
        for key, value in ev.constraint_items(asked_margins(cfg)):
            trial.set_constraint(key, value)
        trial.set_user_attr("eval", ev.as_dict())
        trial.set_user_attr("worker", label)
        trial.set_user_attr("wall_s", time.perf_counter() - t0)
        ran += 1
        if not job.quiet:
            verdict = "feasible" if ev.feasible else "infeasible"
            print(f"trial {trial.number}: RMS e1 {1e3 * ev.rms_e1:.3f} mrad, TV {ev.tv:.3f} N m/s, worst radius "
                  f"{ev.radius_worst:.4f}, {verdict} ({time.perf_counter() - t0:.1f} s, {label})", flush=True)
        interruption.check()  # one that came during the storage writes above: this trial ends as interrupted
        return ev.rms_e1, ev.tv

    def enough(study: Any, _trial: Any) -> None:
        if interruption.requested or counted(study) >= job.target:
            study.stop()

    with _interruptible() as interruption:
        if counted(study) < job.target:
            study.optimize(objective, callbacks=[enough], catch=())
        interruption.check()  # one that came inside Optuna's own bookkeeping: that trial completed, now stop
    return ran


def _child(job: Job, out: Any) -> None:
    try:
        out.put(("ok", work(job, create=False, ready=lambda: out.put(("ready", job.worker)))))
    except KeyboardInterrupt:
        out.put(("interrupted", 0))
    except FlexrtError as e:
        out.put(("error", str(e)))


def run_workers(job: Job, workers: int) -> list[int]:
    """``workers`` local processes sharing the job's study (this process creates it and is worker 0); the
    trials each ran. Ctrl-C stops them all, each marking its running trial failed."""
    if workers == 1:
        return [work(job)]
    job = dataclasses.replace(job, threads=1)  # the workers are the parallelism
    open_study(job, create=True)
    ctx = multiprocessing.get_context("spawn")  # no storage connection inherited across a fork
    queue = ctx.Queue()
    procs = [ctx.Process(target=_child, args=(dataclasses.replace(job, worker=i), queue), daemon=True)
             for i in range(1, workers)]
    for p in procs:
        p.start()
    try:
        early = _ready(queue, procs)  # all start together: this process's imports are done, a child's take seconds
        ran = [work(job, create=False)]
        results = _results(queue, procs, early)
    finally:
        for p in procs:
            p.join(timeout=60)
    for r in results:
        if r[0] == "died":  # its trial is failed and run again by the heartbeat (storage.py)
            print(f"flexrt tune: a worker died ({r[1]}); the others ran on", file=sys.stderr, flush=True)
    errors = [r[1] for r in results if r[0] == "error"]
    if errors:
        raise StudyError(f"a worker failed: {errors[0]}")
    if any(r[0] == "interrupted" for r in results):
        raise KeyboardInterrupt
    if any(r[0] == "died" for r in results):  # it may have died on the last trials, after the others stopped
        ran[0] += work(job, create=False)  # counting its running one: what is left runs here
    return ran + [int(r[1]) if r[0] == "ok" else 0 for r in results]


def _ready(queue: Any, procs: list[Any], timeout: float = READY_TIMEOUT) -> list[tuple[str, Any]]:
    """Wait until every worker process (worker i + 1 is ``procs[i]``) has its study open (its ``("ready", i + 1)``)
    or has ended, at most ``timeout`` [s]; the outcomes that came meanwhile (for :func:`_results`)."""
    import queue as queues

    ended: list[tuple[str, Any]] = []
    ready: set[int] = set()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(i + 1 in ready or p.exitcode is not None for i, p in enumerate(procs)):
            break
        try:
            kind, value = queue.get(timeout=0.5)
        except queues.Empty:
            continue
        if kind == "ready":
            ready.add(int(value))
        else:
            ended.append((kind, value))
    return ended


def _results(queue: Any, procs: list[Any], early: list[tuple[str, Any]] | None = None) -> list[tuple[str, Any]]:
    """Each worker process's ``(outcome, value)`` (``early``: those :func:`_ready` got already); a process that
    ended without one (killed: SIGKILL, the OOM killer) gives ``("died", "exit code N" or "signal N")`` instead of
    leaving this wait hanging. A late ``ready`` is skipped."""
    import queue as queues

    results: list[tuple[str, Any]] = list(early or [])
    while len(results) < len(procs):
        try:
            got = queue.get(timeout=0.5)
            if got[0] != "ready":
                results.append(got)
            continue
        except queues.Empty:
            pass
        if all(p.exitcode is not None for p in procs):  # all gone: what they sent is in the pipe by now
            try:
                while len(results) < len(procs):
                    got = queue.get(timeout=1.0)
                    if got[0] != "ready":
                        results.append(got)
            except queues.Empty:
                codes = [p.exitcode for p in procs]
                dead = [f"signal {-c}" if c < 0 else f"exit code {c}" for c in codes if c != 0]
                results += [("died", why) for why in (dead or ["no result"])][:len(procs) - len(results)]
    return results
