"""The study: one Optuna study in a shared storage, filled by any number of worker processes on any machines.

Every worker runs the same loop (:func:`flexrt.tune.workers.work`): sample a design, evaluate it
(:mod:`flexrt.tune.objective`), record its objectives and constraints (``Trial.set_constraint``: an infeasible trial is
kept and marked, and the samplers prefer feasible ones), until the study holds ``target`` trials that are complete or
running. A worker stopped by SIGINT or SIGTERM marks its running trial failed, so that re-running the same command
resumes at the same count (a failed trial is not counted). The study remembers which controller and search space it was
made for, and refuses to be resumed with another.

The trial of a worker that died without a word (SIGKILL, a lost machine) is failed by the storage's heartbeat
(:mod:`flexrt.tune.storage`, :func:`fail_stale_trials`) and queued again with the same design.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from typing import Any

import numpy as np

from flexrt.config import RunConfig, to_mapping
from flexrt.errors import FlexrtError
from flexrt.tune import space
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













