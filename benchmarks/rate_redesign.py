"""Design E redesigned at a sample rate by one fixed rule (issue 11's 500 Hz / 1 kHz / 2 kHz rows).

    python benchmarks/rate_redesign.py --rate 500 [--trials 300] [--seed 1] [--config config/default.yaml]
                                       [--base design_e] [--reference design_a]

Why a rule and not one set of figures: design E's continuous-time figures (kappa, observer radius, torque
low-pass, command-filter wn) re-discretised at 500 Hz leave its ~52 rad/s tracking mode unstable (check nominal
1.0006): the 2 ms CAN delay plus the low-pass's lag eat its damping. So each rate gets the same search with the
same objective and constraints, and nothing in it is chosen per rate by hand:

- searched: the law's k1..k4 (each a factor of 0.4-6 on design A's), kappa, the observer's Butterworth radius,
  the torque low-pass and the command filter's wn (log-uniform over fixed ranges, capped below Nyquist);
- constraints, all at the searched rate:
  1. ``flexrt check``: observer, nominal loop and every +/-15 % corner stable, the slowest mode settling with a
     time constant under ``--settle`` (1 s: radius <= exp(-T / 1 s), the same margin in time at every rate);
  2. the 17 plants of the tuning trial (P15 and the corners, CAN timing, 2^17 counts on both encoders) stable:
     none diverged nor unstable (a bounded limit cycle at the torque clamp, flexrt/sim/instability.py);
  3. torque TV on P15 no larger than design A's at that rate (the quantisation noise per second grows as the
     rate falls: design A has 3.3 N m/s at 500 Hz, 2.4 at 1 kHz, 1.6 at 2 kHz);
- objective: the worst of the 17 plants' RMS e1 (the robust figure the corners target);
- Optuna's TPE, seeded; the base design's figures are the first trial, so the result is never worse than it.

Prints every feasible trial, then the best with its per-plant figures beside design A's at the same rate, and the
YAML of the controller. The README's "Two encoders" rate table comes from this script.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the flexrt command (flexrt/cli.py): small matrices
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from two_encoder_study import candidate, with_controller  # noqa: E402

from flexrt.config import RunConfig, load_config  # noqa: E402
from flexrt.config.sections import ControllerConfig  # noqa: E402
from flexrt.sim.robustness import requirements  # noqa: E402
from flexrt.sim.stability import check_controller  # noqa: E402
from flexrt.sim.trial import run_trial  # noqa: E402

RANGES = {"kappa": (1e-3, 3.0), "radius": (150.0, 1000.0), "lowpass": (120.0, 1500.0), "wn": (250.0, 2000.0)}
K_FACTOR = (0.4, 6.0)  # each of k1..k4 on design A's
# --wide: the ranges of the robust designs (under R1-R5 the search ran to the low ends of the low-pass and wn)
WIDE = {"kappa": (1e-3, 3.0), "radius": (100.0, 1000.0), "lowpass": (30.0, 1500.0), "wn": (80.0, 2000.0)}


def design(base: ControllerConfig, k_ref: tuple[float, ...], p: dict[str, float]) -> ControllerConfig:
    """The base controller with one trial's figures (``p``: kappa, radius, lowpass, wn, k1..k4 factors), rounded
    as the YAML prints them, so that the config written from it is the design evaluated."""
    cc = candidate(base, float(f"{p['kappa']:.4g}"), round(p["radius"], 1), round(p["lowpass"], 1), round(p["wn"], 1))
    return dataclasses.replace(cc, k=tuple(round(v * p[f"k{i + 1}"], 3) for i, v in enumerate(k_ref)))


def figures(cfg: RunConfig, name: str, cc: ControllerConfig, rate: int, settle: float,
            margins: bool = False) -> dict[str, Any]:
    """The rule's figures of one design at ``rate``; ``feasible`` and, when not, ``fail``. ``margins``: R1-R5 of
    the config's ``margins:`` section are constraints too (checked first: they cost ~0.4 s, the trial ~1 s)."""
    c = with_controller(cfg, name, cc, rate)
    out: dict[str, Any] = {"feasible": False, "limit": math.exp(-1.0 / (rate * settle))}
    if margins:
        req = requirements(c, name)
        out["margins"] = {r.name: r.value for r in req}
        out["violation"] = sum(max(r.value, 0.0) for r in req)
        if out["violation"] > 0.0:
            out["fail"] = "margins " + " ".join(r.name for r in req if not r.met)
            return out
    chk = check_controller(c, name, compiled=True)
    radius = max(chk["observer_radius"], chk["closed_loop_radius"]["nominal"],
                 chk["closed_loop_radius"]["worst_corner"])
    out["radius"] = radius
    if not radius <= out["limit"]:
        out["fail"] = "check"
        return out
    tr = run_trial(c, name, threads=1)
    if not tr.all_stable:  # a plant diverged, or is bounded but unstable (TrialResult.all_stable)
        out["fail"] = "a plant unstable"
        return out
    out.update(e1=tr.rms_e1 * 1e3, tv=float(tr.tv[0]), worst=float(np.max(tr.rms_e1)) * 1e3)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="config/default.yaml")
    ap.add_argument("--rate", type=int, required=True)
    ap.add_argument("--base", default="design_e")
    ap.add_argument("--reference", default="design_a")
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--settle", type=float, default=1.0, help="slowest mode's time constant at most [s]")
    ap.add_argument("--k-range", type=float, nargs=2, default=K_FACTOR, metavar=("LO", "HI"),
                    help=f"each of k1..k4 as a factor on the reference's (default {K_FACTOR[0]:g} {K_FACTOR[1]:g})")
    ap.add_argument("--wide", action="store_true",
                    help="the wider ranges of WIDE (robust designs run to RANGES' low ends of low-pass and wn)")
    ap.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe",
                    help="cmaes: a local CMA-ES search from the best design of --enqueue-from (its refinement)")
    ap.add_argument("--sigma", type=float, default=0.03, help="cmaes: the first step, a share of each range")
    ap.add_argument("--enqueue-from", default=None, metavar="STUDY",
                    help="start with the 10 best feasible designs of this study in --storage")
    ap.add_argument("--margins", action="store_true", help="R1-R5 of the config's margins: section as constraints")
    ap.add_argument("--timeout", type=float, default=None, help="stop the search after this many minutes")
    ap.add_argument("--storage", default=None, help="an Optuna storage URL: the study resumes there")
    ap.add_argument("--study", default=None, help="the study's name in --storage")
    args = ap.parse_args()
    import optuna

    warnings.simplefilter("ignore", RuntimeWarning)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    cfg = load_config(args.config)
    ref_cc = cfg.controllers[args.reference]
    ref = run_trial(with_controller(cfg, args.reference, ref_cc, args.rate), args.reference, threads=1)
    ref_e1, tv_max = ref.rms_e1 * 1e3, float(ref.tv[0])
    print(f"{args.reference} at {args.rate} Hz: P15 {ref_e1[0]:.3f} mrad, worst plant {ref_e1.max():.3f}, "
          f"TV {tv_max:.3f} N m/s (the TV budget)", flush=True)
    base = cfg.controllers[args.base]
    assert base.observer.design is not None
    nyquist = math.pi * args.rate

    def objective(trial: optuna.Trial) -> float:
        p = {k: trial.suggest_float(k, lo, min(hi, 0.95 * nyquist) if k in ("lowpass", "wn") else hi, log=True)
             for k, (lo, hi) in (WIDE if args.wide else RANGES).items()}
        p.update({f"k{i}": trial.suggest_float(f"k{i}", *args.k_range, log=True) for i in range(1, 5)})
        f = figures(cfg, args.base, design(base, ref_cc.k, p), args.rate, args.settle, args.margins)
        if "fail" not in f and f["tv"] > tv_max:
            f["fail"] = "TV"
        trial.set_user_attr("figures", {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in f.items()})
        if "fail" in f:  # infeasible: ranked behind every feasible design, by how far off it is
            if f["fail"].startswith("margins"):
                return 1e4 + 1e3 * f["violation"]
            return 1e3 + (1e3 * max(f["radius"] - f["limit"], 0.0) if f["fail"] == "check" else
                          1e2 if f["fail"] == "a plant unstable" else f["tv"] / tv_max)
        print(f"{trial.number:4d} feasible: " + " ".join(f"{k} {v:.4g}" for k, v in p.items()) +
              f" -> worst {f['worst']:.3f} P15 {f['e1'][0]:.3f} mrad, TV {f['tv']:.3f}, radius {f['radius']:.4f}",
              flush=True)
        return f["worst"]

    best: list[Any] = []
    if args.enqueue_from:
        other = optuna.load_study(study_name=args.enqueue_from, storage=args.storage)
        done = [t for t in other.trials if t.value is not None and "fail" not in t.user_attrs.get("figures", {})]
        best = sorted(done, key=lambda t: t.value)[:10]
    if args.sampler == "cmaes":
        if not best:
            ap.error("--sampler cmaes starts from the best design of --enqueue-from: give a study with a feasible one")
        with warnings.catch_warnings():  # x0 and sigma0 are deprecated since Optuna 4.9 (kept until 6, pyproject)
            warnings.simplefilter("ignore", FutureWarning)
            sampler: Any = optuna.samplers.CmaEsSampler(x0=dict(best[0].params), sigma0=args.sigma, seed=args.seed)
    else:
        sampler = optuna.samplers.TPESampler(seed=args.seed, multivariate=True)
    study = optuna.create_study(sampler=sampler, storage=args.storage, study_name=args.study,
                                load_if_exists=args.storage is not None)
    if not study.trials:
        for t in best:
            study.enqueue_trial(t.params)
    if not study.trials:
        study.enqueue_trial({"kappa": base.kappa, "radius": base.observer.design.radius,
                             "lowpass": base.torque_lowpass or 1000.0, "wn": base.filter.wn,
                             **{f"k{i + 1}": v / r for i, (v, r) in enumerate(zip(base.k, ref_cc.k, strict=True))}})
    study.optimize(objective, n_trials=args.trials, timeout=None if args.timeout is None else 60 * args.timeout)
    f = study.best_trial.user_attrs["figures"]
    if "fail" in f:
        print(f"none of {len(study.trials)} trials met the rule (best: {f}; the base: "
              f"{study.trials[0].user_attrs['figures']})")
        return 1
    p = study.best_params
    e1 = np.array(f["e1"])
    print(f"best (trial {study.best_trial.number}): k factors {[round(p[f'k{i}'], 3) for i in range(1, 5)]}, "
          f"kappa {p['kappa']:.4g}, radius {p['radius']:.1f} rad/s, "
          f"torque_lowpass {p['lowpass']:.1f} rad/s, wn {p['wn']:.1f} rad/s; radius {f['radius']:.4f} "
          f"(limit {f['limit']:.4f})")
    print(f"  RMS e1: P15 {e1[0]:.3f} mrad, corners {e1[1:].min():.3f}-{e1[1:].max():.3f} "
          f"({args.reference}: {ref_e1[0]:.3f}, {ref_e1[1:].min():.3f}-{ref_e1[1:].max():.3f}); per-plant ratio to "
          f"{args.reference} {np.min(e1 / ref_e1):.3f}-{np.max(e1 / ref_e1):.3f}; TV {f['tv']:.3f} N m/s "
          f"({args.reference} {tv_max:.3f})")
    cc = design(base, ref_cc.k, p)
    print(f"  yaml: k: {list(cc.k)}, kappa: {cc.kappa:.4g}, torque_lowpass: {cc.torque_lowpass:.1f}, "
          f"filter.wn: {cc.filter.wn:.1f}, observer.design: {{pattern: butterworth, radius: {p['radius']:.1f}}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
