"""Tuning from the paper's numbers, run as a user runs it (``flexrt check``, ``flexrt sim``, ``flexrt tune``).

    python benchmarks/tune_bench.py [--config config/tune-from-paper.yaml] [--trials 300] [--workers 2]
        [--pick HOW ...] [--out runs/tune-bench] [--page docs/results/commissioning.md]

1. ``flexrt check CONFIG --json --no-margins`` and ``flexrt sim CONFIG --out OUT/start``: the starting design's
   worst-corner radius and how it runs (its RMS e1 and TV, or when it diverged);
2. ``flexrt tune CONFIG --trials N --workers W --out OUT/tune --quiet`` (and ``--pick``, if given): the search,
   whose ``study.json`` has the counts, the pick and the reference controllers (``tune.compare``).

Prints the table (:func:`tune_table`: start, pick, references) and the study's counts under it
(:func:`tune_summary`); ``--page`` writes both as the results page's ``tune`` block (:mod:`results_page`). An
``OUT/tune`` that holds a study already is refused: ``flexrt tune`` would resume it, and the counts would not be
this run's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_page import (  # noqa: E402 - the benchmarks folder is not a package
    ROOT,
    block,
    command_line,
    load_average,
    machine,
    publish,
)

FLEXRT = [sys.executable, "-m", "flexrt"]


def _flexrt(args: list[str], log: Path) -> subprocess.CompletedProcess[str]:
    """``flexrt ARGS`` from the checkout; its stdout and stderr also go to ``log``."""
    res = subprocess.run([*FLEXRT, *args], cwd=ROOT, capture_output=True, text=True)
    log.write_text(res.stdout + res.stderr)
    return res


def start_figures(check: dict[str, Any], sim: dict[str, Any]) -> dict[str, Any]:
    """The starting design's figures: ``check`` is ``flexrt check --json``'s report, ``sim`` the ``flexrt sim``
    run folder's ``metrics.json``; its first controller."""
    name = next(iter(sim["controllers"]))
    s = sim["controllers"][name]
    c = check["controllers"][name]
    return {"controller": name, "diverged_at": s.get("diverged_at"), "rms_e1": s.get("rms_e1"),
            "tv": s.get("tv_tau"), "radius_worst": c["closed_loop_radius"]["worst_corner"]}


def _num(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if v is None or v == float("inf") else f"{scale * float(v):.{digits}f}"


def tune_table(start: dict[str, Any], study: dict[str, Any]) -> str:
    """The start (:func:`start_figures`), the picked trial and each reference of ``study`` (``study.json``)."""
    lines = ["| design | RMS e1 [mrad] | TV [N m/s] | worst-corner radius | plants diverged (of 17) |",
             "|---|---|---|---|---|"]
    if start.get("diverged_at") is not None:
        run = f"diverges at {float(start['diverged_at']):.2f} s | -"
    else:
        run = f"{_num(start['rms_e1'], 1e3)} | {_num(start['tv'])}"
    lines.append(f"| start: `{start['controller']}` of the config | {run} | {_num(start['radius_worst'], digits=4)} "
                 f"| - |")
    pick = study["picked"]
    fig = pick.get("figures") or {}
    lines.append(f"| tuned: trial {pick['trial']} ({study.get('pick', 'picked')}) | **{_num(pick['rms_e1'], 1e3)}** "
                 f"| **{_num(pick['tv'])}** | {_num(fig.get('radius_worst'), digits=4)} "
                 f"| {_diverged(fig.get('diverged'))} |")
    for name, e in (study.get("references") or {}).items():
        lines.append(f"| reference `{name}` (`tune.compare`) | {_num(e.get('rms_e1'), 1e3)} | {_num(e.get('tv'))} "
                     f"| {_num(e.get('radius_worst'), digits=4)} | {_diverged(e.get('diverged'))} |")
    return "\n".join(lines)


def _diverged(v: Any) -> str:
    if v is None:
        return "-"
    return "not simulated" if int(v) < 0 else f"{int(v)}"


def tune_summary(study: dict[str, Any]) -> str:
    """The study's counts, its time, the front and the picked point's parameters."""
    trials = study.get("trials") or {}
    ran = study.get("ran_now") or []
    by = f" ({' + '.join(map(str, ran))} by the {len(ran)} workers)" if len(ran) > 1 else ""
    params = ", ".join(f"{k} {_g(v)}" for k, v in (study["picked"].get("params") or {}).items())
    worst = (study["picked"].get("figures") or {}).get("worst_corner_rms_e1")
    return (f"{trials.get('complete', 0)} complete trials{by} in {float(study.get('wall_s', 0.0)) / 60:.1f} min, "
            f"{study.get('feasible', 0)} feasible, a front of {study.get('front_size', 0)}; seed {study.get('seed')}, "
            f"{_g(study.get('search_duration'))} s per trial. The pick: {params}"
            + (f"; worst-corner RMS e1 {1e3 * float(worst):.3f} mrad." if worst is not None else "."))


def _g(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_g(x) for x in v) + "]"
    return str(v)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=Path("config/tune-from-paper.yaml"))
    p.add_argument("--trials", type=int, default=300)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--pick", nargs="+", default=None, help="flexrt tune's --pick (default: its own, the knee)")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "tune-bench")
    p.add_argument("--page", type=Path, help="write the table into this results page's 'tune' block")
    args = p.parse_args(argv)
    out = (ROOT / args.out).resolve()
    if (out / "tune" / "study.log").exists():
        print(f"tune_bench: {out / 'tune'} holds a study already (flexrt tune would resume it): give a new --out",
              file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    start = load_average()
    check = _flexrt(["check", str(args.config), "--json", "--no-margins"], out / "check.log")
    sim = _flexrt(["sim", str(args.config), "--out", str(out / "start"), "--no-plots"], out / "sim.log")
    if not (out / "start" / "metrics.json").exists() or not check.stdout.strip():
        print(f"tune_bench: the start's check (exit {check.returncode}) or sim (exit {sim.returncode}) gave no "
              f"figures: see {out}", file=sys.stderr)
        return 1
    first = start_figures(json.loads(check.stdout), json.loads((out / "start" / "metrics.json").read_text()))
    tune = _flexrt(["tune", str(args.config), "--trials", str(args.trials), "--workers", str(args.workers), "--out",
                    str(out / "tune"), "--quiet", *(["--pick", *args.pick] if args.pick else [])], out / "tune.log")
    study_path = out / "tune" / "study.json"
    if tune.returncode != 0 or not study_path.exists():
        lines = (tune.stderr or tune.stdout).strip().splitlines()
        print(f"tune_bench: flexrt tune exit {tune.returncode}: {lines[-1] if lines else 'no output'}", file=sys.stderr)
        return 1
    study = json.loads(study_path.read_text())
    table, after = tune_table(first, study), tune_summary(study)
    print(table)
    print(after)
    if args.page is not None:
        text = block(table, command_line("benchmarks/tune_bench.py", argv), machine((start, load_average())), after)
        if not publish(args.page, "tune", text, "tune_bench"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
