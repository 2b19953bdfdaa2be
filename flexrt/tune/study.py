"""The study: one Optuna study in a shared storage, filled by any number of worker processes on any machines.

Every worker runs the same loop (:func:`work`): sample a design, evaluate it (:mod:`flexrt.tune.objective`),
record its objectives and constraints (``Trial.set_constraint``: an infeasible trial is kept and marked, and the
samplers prefer feasible ones), until the study holds ``target`` trials that are complete or running. A
worker stopped by SIGINT or SIGTERM marks its running trial failed, so that re-running the same command resumes at
the same count (a failed trial is not counted). The study remembers which controller and search space it was made
for, and refuses to be resumed with another.

The trial of a worker that died without a word (SIGKILL, a lost machine) is failed by the storage's heartbeat
(:mod:`flexrt.tune.storage`, :func:`fail_stale_trials`) and queued again with the same design.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import os
import signal
import socket
import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from flexrt.config import RunConfig, to_mapping
from flexrt.errors import FlexrtError
from flexrt.rt.sighandlers import handling
from flexrt.tune import space
from flexrt.tune.objective import asked_margins, evaluate
from flexrt.tune.storage import open_storage

COUNTED = ("COMPLETE", "RUNNING")  # trial states that count towards --trials (a queued one is run first)
CONSTRAINTS = ("observer_radius", "radius_nominal", "radius_worst", "diverged")


class StudyError(FlexrtError):
    """The study cannot be used as asked (made for another controller or search space)."""

    exit_code = 2


@dataclasses.dataclass(frozen=True)
class Job:
    """What a worker needs: the config, the controller tuned, the study's name and storage URL, the total trial
    count, the base seed (None: random), this worker's index (seeds differ between workers) and the threads a
    trial's plants run on (None: one per CPU; 1 when several local workers share the CPUs)."""

    cfg: RunConfig
    controller: str
    study: str
    storage: str
    target: int
    seed: int | None
    worker: int = 0
    quiet: bool = False
    threads: int | None = None


def fingerprint(cfg: RunConfig, name: str) -> str:
    """What a study is bound to: the tuned controller's kind, the search space and the judgement (the tune
    section without its seed and reference config), as JSON."""
    tune = dataclasses.replace(cfg.tune, seed=None, compare=None, controller=None)
    return json.dumps({"controller": name, "kind": cfg.controllers[name].kind, "tune": to_mapping(tune)},
                      sort_keys=True)


def _sampler(cfg: RunConfig, seed: int | None) -> Any:
    import optuna

    if cfg.tune.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed)
    with warnings.catch_warnings():  # multivariate TPE with grouping: "experimental" since Optuna 2.2, the
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # way for a conditional space
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, group=True)


def _worker_seed(base: int | None, worker: int, existing: int) -> int | None:
    """A seed for this worker and this resume point: the same command gives the same designs, and a resumed or a
    second worker does not replay the first's random start."""
    if base is None:
        return None
    return int(np.random.SeedSequence([base, worker, existing]).generate_state(1)[0])


def counted(study: Any) -> int:
    """The trials that count towards the target: complete, or running in a live worker (a dead worker's running
    trial is failed first, and its design queued again: :func:`fail_stale_trials`)."""
    from optuna.trial import TrialState

    fail_stale_trials(study)
    return len(study.get_trials(deepcopy=False, states=tuple(TrialState[s] for s in COUNTED)))


def fail_stale_trials(study: Any) -> None:
    """Fail the running trials of dead workers now (``optuna.storages.fail_stale_trials``: a heartbeat older than
    the storage's grace period, or on the journal a process of this machine that is gone), each queued again by
    the storage's callback, so that :func:`counted` counts live trials only. Optuna does this before each new
    trial too; a resumed study needs it before its count."""
    import optuna

    own = getattr(study._storage, "fail_stale_trials", None)  # the journal's heartbeat (flexrt.tune.liveness)
    if own is not None:
        own(study)
        return
    with warnings.catch_warnings():  # "experimental" since Optuna 2.9
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)


def open_study(job: Job, create: bool) -> Any:
    """The job's study, created if ``create`` and missing (then its first trials are the configured controller's
    own design, and its gains under the other structures: :func:`~flexrt.tune.space.start_points`), else loaded;
    StudyError if it was made for another controller or space."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # flexrt prints its own line per trial; an interrupted
    storage = open_storage(job.storage)  # trial's warning would carry a traceback
    mark = fingerprint(job.cfg, job.controller)
    names = [s.study_name for s in optuna.get_all_study_summaries(storage, include_best_trial=False)]
    if job.study not in names:
        if not create:
            raise StudyError(f"--study {job.study}: no such study in the storage")
        try:
            study = optuna.create_study(study_name=job.study, storage=storage, directions=["minimize", "minimize"])
        except optuna.exceptions.DuplicatedStudyError:  # another worker created it just now
            return open_study(job, create=False)
        study.set_user_attr("fingerprint", mark)
        cc = job.cfg.controllers[job.controller]
        for params in space.start_points(job.cfg.tune, cc, job.cfg.sensing.delay_periods):
            study.enqueue_trial(params)
    else:
        study = optuna.load_study(study_name=job.study, storage=storage)
        for _ in range(50):  # its creator sets the fingerprint right after creating it
            if "fingerprint" in study.user_attrs:
                break
            time.sleep(0.1)
    if study.user_attrs.get("fingerprint") != mark:
        was = json.loads(study.user_attrs.get("fingerprint", "{}") or "{}")
        raise StudyError(f"--study {job.study}: made for controller {was.get('controller')!r} "
                         f"({was.get('kind')}) with another tune: section; give another --study or the same config")
    fail_stale_trials(study)
    seed = _worker_seed(job.seed, job.worker, len(study.trials))
    return optuna.load_study(study_name=job.study, storage=storage, sampler=_sampler(job.cfg, seed))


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


def work(job: Job, create: bool = True) -> int:
    """Run trials until the study holds ``job.target`` counted trials; returns how many this worker ran."""
    study = open_study(job, create)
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
        out.put(("ok", work(job, create=False)))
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
        ran = [work(job, create=False)]
        results = _results(queue, procs)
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


def _results(queue: Any, procs: list[Any]) -> list[tuple[str, Any]]:
    """Each worker process's ``(outcome, value)``; a process that ended without one (killed: SIGKILL, the OOM
    killer) gives ``("died", "exit code N" or "signal N")`` instead of leaving this wait hanging."""
    import queue as queues

    results: list[tuple[str, Any]] = []
    while len(results) < len(procs):
        try:
            results.append(queue.get(timeout=0.5))
            continue
        except queues.Empty:
            pass
        if all(p.exitcode is not None for p in procs):  # all gone: what they sent is in the pipe by now
            try:
                while len(results) < len(procs):
                    results.append(queue.get(timeout=1.0))
            except queues.Empty:
                codes = [p.exitcode for p in procs]
                dead = [f"signal {-c}" if c < 0 else f"exit code {c}" for c in codes if c != 0]
                results += [("died", why) for why in (dead or ["no result"])][:len(procs) - len(results)]
    return results

