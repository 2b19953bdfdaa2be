"""Commissioning, end to end on the emulator: identify, then tune, then check, then the bench.

    python benchmarks/commission.py [--out runs/commission] [--trials 150] [--workers 2] [--pick max-tv 2.4]
                                    [--config config/default.yaml] [--reuse] [--duration S]
                                    [--page docs/results/commissioning.md]

The emulated arm plays the config's true plant (``plant.perturbation``, P15 for config/default.yaml) throughout;
the controller side never sees it:

1. ``flexrt identify CONFIG`` fits the arm's model over the bus (``identified.yaml``);
2. ``model.yaml``: CONFIG with that model as its plant and no perturbation (what the user knows now), design A as the
   start of the search; ``flexrt tune model.yaml`` tunes it (``tune/tuned.yaml``), picking by default the best
   tracking at design A's smoothness or better (``--pick max-tv 2.4``: TV at most 2.4 N m/s);
3. ``flexrt check`` and ``flexrt sim`` on ``tuned.yaml``: the tuned design on the identified model;
4. ``bench.yaml``: ``tuned.yaml`` with the emulator's arm put back: a perturbation relative to the identified model
   that makes I, J, K and MgL the original truth (this script knows it because it plays the arm; the friction
   the emulator plays is the identified one, within ~2 % of the original). ``flexrt hil bench.yaml`` runs it.

Prints each step's figures and the bench's tracking against the tuned simulation (issue 10's target: within 10 %),
then the table of the steps (:func:`commission_table`); ``--page`` writes it as the results page's ``commission``
block (:mod:`results_page`: date, commit, machine and load, this command, the wall time).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
FLEXRT = [sys.executable, "-m", "flexrt"]
AXES = ("I", "J", "K", "MgL")

sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import (  # noqa: E402 - the benchmarks folder is not a package
    block,
    command_line,
    load_average,
    machine,
    publish,
)


def _run(args: list[str], log: Path, stdout: Path | None = None) -> int:
    """``flexrt ...``; its output to ``log`` (``stdout``: its standard output alone there, the rest to ``log``)."""
    print("$ flexrt " + " ".join(args[3:]), flush=True)
    with open(log, "w") as f:
        if stdout is None:
            return subprocess.run(args, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT).returncode
        with open(stdout, "w") as g:
            return subprocess.run(args, cwd=ROOT, stdout=g, stderr=f).returncode


def _mgl(plant: dict[str, Any]) -> float:
    return float(plant["M"]) * float(plant["g"]) * float(plant["L"])


def truth(plant: dict[str, Any]) -> dict[str, float]:
    """The emulated arm's I, J, K, MgL: the config's nominal model times (1 + perturbation)."""
    p = plant.get("perturbation") or {}
    nominal = {"I": float(plant["I"]), "J": float(plant["J"]), "K": float(plant["K"]), "MgL": _mgl(plant)}
    return {a: nominal[a] * (1.0 + float(p.get(a, 0.0))) for a in AXES}


def _corner(corner: dict[str, float]) -> str:
    return ", ".join(f"{a} {100 * v:+.0f}" for a, v in corner.items()) + " %" if corner else "-"


def commission_table(r: dict[str, Any]) -> str:
    """The steps' figures, from what :func:`main` gathered (``r``; a step that did not run: none of its keys)."""
    lines = ["| step | result |", "|---|---|"]
    if "identified" in r:
        exc = r.get("excitation") or {}
        lines.append(f"| identify ({_g(exc.get('seconds_used'))} s of excitation, {exc.get('runs', '?')} run(s)) | "
                     + ", ".join(f"{a} {100 * (r['identified'][a] / r['truth'][a] - 1):+.2f} %" for a in AXES) + " |")
    if "study" in r:
        st = r["study"]
        pick = st["picked"]
        fig = pick.get("figures") or {}
        lines.append(f"| tune, {st['trials'].get('complete', 0)} trials, {len(st.get('ran_now') or [])} workers | "
                     f"{st.get('feasible')} feasible, front of {st.get('front_size')}; picked trial {pick['trial']} "
                     f"({st.get('pick')}): RMS e1 {1e3 * pick['rms_e1']:.3f} mrad at TV {pick['tv']:.3f} N m/s, "
                     f"worst-corner radius {_g(fig.get('radius_worst'))} |")
    elif "tune_error" in r:
        lines.append(f"| tune | {r['tune_error']} |")
    if "check" in r:
        c = r["check"]
        cl = c.get("closed_loop_radius") or {}
        lines.append(f"| check | observer {_g(c.get('observer_radius'))}, loop {_g(cl.get('nominal'))} nominal / "
                     f"{_g(cl.get('worst_corner'))} worst corner ({_corner(c.get('worst_corner') or {})}): "
                     f"{'stable' if c.get('stable') else 'NOT stable'} |")
    if "sim" in r:
        lines.append(f"| sim, identified model | {1e3 * r['sim']['rms_e1']:.3f} mrad, TV {r['sim']['tv_tau']:.3f} "
                     f"N m/s |")
    if "hil" in r:
        h, t = r["hil"], r.get("timing") or {}
        end = "" if t.get("completed") else f"; ended: {t.get('end') or t.get('error')}"
        lines.append(f"| hil, the true arm ({_g(r.get('duration'))} s) | {1e3 * h['rms_e1_bench']:.3f} mrad (offline "
                     f"on the true arm {1e3 * h['rms_e1_offline']:.3f}), {t.get('missed')} of {t.get('cycles')} "
                     f"samples missed{end} |")
        if "sim" in r:
            rel = h["rms_e1_bench"] / r["sim"]["rms_e1"] - 1.0
            lines.append(f"| **bench vs the tuned simulation** | **{100 * rel:+.1f} %** (target: within 10 %) |")
    return "\n".join(lines)


def _g(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "commission")
    ap.add_argument("--trials", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pick", nargs="+", default=["max-tv", "2.4"], help="flexrt tune's --pick (default max-tv 2.4)")
    ap.add_argument("--reuse", action="store_true", help="keep an earlier identification in --out (the tune study "
                    "resumes by itself)")
    ap.add_argument("--duration", type=float, default=None, help="seconds of the bench (flexrt hil --duration; "
                    "default: the config's)")
    ap.add_argument("--page", type=Path, help="write the table into this results page's 'commission' block")
    args = ap.parse_args(argv)
    start, t0 = load_average(), time.monotonic()
    gathered: dict[str, Any] = {}
    code = steps(args, gathered)
    table = commission_table(gathered)
    print(table)
    if args.page is not None:
        wall = time.monotonic() - t0
        after = f"{int(wall // 60)} min {wall % 60:.0f} s in all" + ("." if code == 0 else "; a step failed (exit 1).")
        text = block(table, command_line("benchmarks/commission.py", argv), machine((start, load_average())), after)
        if not publish(args.page, "commission", text, "commission"):
            return 2
    return code


def steps(args: argparse.Namespace, r: dict[str, Any]) -> int:
    """The sequence; each step's figures into ``r`` as it goes (what :func:`commission_table` shows)."""
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    original = yaml.safe_load(args.config.read_text())
    true = truth(original["plant"])

    code = 0
    if not (args.reuse and (out / "ident" / "identified.yaml").exists()):
        code = _run([*FLEXRT, "identify", str(args.config.resolve()), "--out", str(out / "ident")],
                    out / "identify.log")
    ident = yaml.safe_load((out / "ident" / "identified.yaml").read_text())["plant"]
    found = {"I": ident["I"], "J": ident["J"], "K": ident["K"], "MgL": _mgl(ident)}
    r.update(identified=found, truth=true)
    if (out / "ident" / "identify.json").exists():
        r["excitation"] = json.loads((out / "ident" / "identify.json").read_text()).get("excitation")
    print(f"identify (exit {code}): " + ", ".join(f"{a} {100 * (found[a] / true[a] - 1):+.2f} %" for a in AXES))

    model = dict(original, name="commission-model", plant={**ident, "perturbation": {}},
                 controllers={"design_a": original["controllers"]["design_a"]},
                 tune={**original.get("tune", {}), "controller": "design_a", "seed": args.seed})
    model.setdefault("hil", {})
    model["hil"] = {**model["hil"], "controller": "design_a"}
    (out / "model.yaml").write_text(yaml.safe_dump(model, sort_keys=False))
    code = _run([*FLEXRT, "tune", str(out / "model.yaml"), "--trials", str(args.trials), "--workers",
                 str(args.workers), "--out", str(out / "tune"), "--quiet", "--pick", *args.pick], out / "tune.log")
    tuned_path = out / "tune" / "tuned.yaml"
    print(f"tune (exit {code}): " + " / ".join((out / "tune.log").read_text().strip().splitlines()[-3:]))
    if code != 0 or not tuned_path.exists():
        r["tune_error"] = f"exit {code}, see {out / 'tune.log'}"
        return 1
    r["study"] = json.loads((out / "tune" / "study.json").read_text())

    code = _run([*FLEXRT, "check", str(tuned_path), "--json"], out / "check.log", out / "check.json")
    print(f"check (exit {code}): " + " ".join((out / "check.json").read_text().split())[:300])
    code = _run([*FLEXRT, "sim", str(tuned_path), "--out", str(out / "sim")], out / "sim.log")
    tuned = yaml.safe_load(tuned_path.read_text())
    name = tuned["hil"]["controller"]
    sim = json.loads((out / "sim" / "metrics.json").read_text())["controllers"][name]
    r["sim"] = sim
    r["check"] = json.loads((out / "check.json").read_text())["controllers"][name]
    print(f"sim (exit {code}): {name} on the identified model: RMS e1 {1e3 * sim['rms_e1']:.3f} mrad, "
          f"TV {sim['tv_tau']:.3f} N m/s")

    bench = dict(tuned, name="commission-bench")
    bench["plant"] = {**tuned["plant"], "perturbation": {a: true[a] / found[a] - 1.0 for a in AXES}}
    (out / "bench.yaml").write_text(yaml.safe_dump(bench, sort_keys=False))
    seconds = [] if args.duration is None else ["--duration", f"{args.duration:g}"]
    code = _run([*FLEXRT, "hil", str(out / "bench.yaml"), "--out", str(out / "hil"), *seconds], out / "hil.log")
    cmp = json.loads((out / "hil" / "metrics.json").read_text())["comparison"]
    t = json.loads((out / "hil" / "timing.json").read_text())
    r.update(hil=cmp, timing=t, duration=t["cycles"] * t["period_s"] if t.get("period_s") else None)
    rel = cmp["rms_e1_bench"] / sim["rms_e1"] - 1.0
    print(f"hil (exit {code}): RMS e1 bench {1e3 * cmp['rms_e1_bench']:.3f} mrad, offline on the true arm "
          f"{1e3 * cmp['rms_e1_offline']:.3f} mrad; missed {t['missed']} of {t['cycles']}")
    print(f"bench vs the tuned simulation: {100 * rel:+.1f} % (target within 10 %)")
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
