"""``flexrt tune CONFIG --trials N --out DIR``: robust multi-objective gain tuning of one controller (Optuna).

Searches the controller's gains (``tune:`` section, :mod:`flexrt.config.tune`) for low RMS e1 and low torque TV
on the configured true plant, with every +/-spread corner plant stable (linearised radius and simulation). The
study lives in ``--storage`` (default: a journal file in ``--out``): re-running the same command resumes it
(``--trials`` is the total), and any number of workers on any machines can run the same command with the same
``--study`` and ``--storage`` to share it. Then writes the front and the picked design (:mod:`flexrt.tune.report`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from flexrt.commands.outdir import run_folder, writing_to
from flexrt.config import load_config
from flexrt.config.overrides import check_flag
from flexrt.errors import ConfigError

PICKS = ("knee", "min-e1", "max-tv")


def register(sub: Any) -> None:
    p = sub.add_parser("tune", help="tune a controller's gains: Pareto front of RMS e1 vs torque TV (Optuna)",
                       description=__doc__)
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--trials", type=int, required=True, help="total trials of the study (resuming counts those done)")
    p.add_argument("--out", type=Path, required=True, help="output folder (the default storage lives there too)")
    p.add_argument("--seed", type=int, default=None, help="sampler seed (default tune.seed; none: random)")
    p.add_argument("--controller", default=None, help="the controller tuned (default tune.controller, else the first)")
    p.add_argument("--study", default=None, help="study name (default <config name>-<controller>)")
    p.add_argument("--storage", default=None,
                   help="Optuna storage: a file path (journal), sqlite:///PATH, postgresql://USER:PW@HOST/DB or "
                        "grpc://HOST:PORT (default OUT/study.log)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes sharing the study (default 1)")
    p.add_argument("--pick", nargs="+", default=["knee"], metavar="HOW",
                   help="the design written to tuned.yaml: knee, min-e1 or max-tv X (TV <= X N m/s)")
    p.add_argument("--quiet", action="store_true", help="no line per trial")
    p.set_defaults(func=run)


def _pick(values: list[str]) -> tuple[str, float | None]:
    how = values[0]
    if how not in PICKS:
        raise ConfigError(f"--pick: must be knee, min-e1 or max-tv X, got {how!r}")
    if how != "max-tv":
        if len(values) != 1:
            raise ConfigError(f"--pick {how}: takes no value")
        return how, None
    if len(values) != 2:
        raise ConfigError("--pick max-tv: needs the TV bound X [N m/s], e.g. --pick max-tv 2.4")
    try:
        x = float(values[1])
    except ValueError:
        raise ConfigError(f"--pick max-tv: X must be a number, got {values[1]!r}") from None
    return how, check_flag(x, "(0, 1e9] N m/s", "--pick max-tv")


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    check_flag(args.trials, "[1, 1000000] trials", "--trials")
    check_flag(args.workers, "[1, 256] processes", "--workers")
    check_flag(args.seed, "[0, 4294967295]", "--seed")
    how, tv_max = _pick(args.pick)
    name = args.controller or cfg.tune.controller or next(iter(cfg.controllers))
    if name not in cfg.controllers:
        raise ConfigError(f"--controller: names no controller (have: {', '.join(cfg.controllers)})")
    from flexrt.tune import report  # once the input is valid (commands/__init__.py)
    from flexrt.tune.study import Job
    from flexrt.tune.workers import run_workers

    compare = report.compare_path(cfg, Path(args.config))
    seed = args.seed if args.seed is not None else cfg.tune.seed
    study = args.study or f"{cfg.name}-{name}"
    with run_folder(args.out, "--out"), writing_to(args.out):
        storage = args.storage or str(args.out / "study.log")
        job = Job(cfg, name, study, storage, args.trials, seed, quiet=args.quiet)
        t0 = time.perf_counter()
        ran = run_workers(job, args.workers)
        wall = time.perf_counter() - t0
        print(f"flexrt tune: {sum(ran)} trials run now ({' + '.join(map(str, ran))} by {len(ran)} workers) in "
              f"{wall:.1f} s", flush=True)
        return _report(args, cfg, job, compare, how, tv_max, ran, wall)


def _report(args: argparse.Namespace, cfg: Any, job: Any, compare: Path | None, how: str, tv_max: float | None,
            ran: list[int], wall: float) -> int:
    from optuna.trial import TrialState

    from flexrt.tune import front as fr
    from flexrt.tune import report
    from flexrt.tune.objective import margins_used
    from flexrt.tune.storage import redact
    from flexrt.tune.study import open_study

    study = open_study(job, create=False)
    trials = study.get_trials(deepcopy=False)
    points = fr.feasible_points(study)
    front = report.full_duration_front(cfg, job.controller, fr.pareto(points))
    chosen = fr.pick(front, how, tv_max)
    refs = report.evaluate_references(cfg, compare, args.out / "reference.json")
    states = {s.name.lower(): sum(1 for t in trials if t.state == s) for s in TrialState}
    summary = {
        "study": job.study, "storage": redact(job.storage), "controller": job.controller,
        "kind": cfg.controllers[job.controller].kind, "target": job.target, "trials": states,
        "feasible": len(points), "front_size": len(front), "sampler": cfg.tune.sampler, "seed": job.seed,
        "search_duration": cfg.tune.duration or cfg.duration, "duration": cfg.duration,
        "ran_now": ran, "wall_s": wall, "pick": how if tv_max is None else f"{how} {tv_max:g}",
        "picked": {"trial": chosen.number, "rms_e1": chosen.rms_e1, "tv": chosen.tv, "params": chosen.params,
                   "figures": chosen.figures},
        "references": {n: e.as_dict() for n, e in refs.items()},
        "margins": margins_used(cfg),
    }
    report.write(args.out, cfg, job.controller, front, chosen, refs, [(p.rms_e1, p.tv) for p in points], summary,
                 compare)
    done = states["complete"]
    print(f"study {job.study}: {done} complete trials ({len(points)} feasible), front of {len(front)}")
    print("margins asked: " + ("; ".join(summary["margins"]) or "none (margins: all null)"))
    print(f"picked ({summary['pick']}): trial {chosen.number}, RMS e1 {1e3 * chosen.rms_e1:.3f} mrad, "
          f"TV {chosen.tv:.3f} N m/s, worst-corner radius {chosen.figures['radius_worst']:.4f}")
    for n, e in refs.items():
        print(f"reference {n}: RMS e1 {1e3 * e.rms_e1:.3f} mrad, TV {e.tv:.3f} N m/s")
    print(f"tuned config: {args.out / 'tuned.yaml'}")
    return 0
