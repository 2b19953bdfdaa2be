"""Commissioning, end to end on the emulator: identify, then tune, then check, then the bench.

    python benchmarks/commission.py [--out runs/commission] [--trials 150] [--workers 2] [--pick max-tv 2.4]
                                    [--config config/default.yaml] [--reuse]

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

Prints each step's figures and the bench's tracking against the tuned simulation (issue 10's target: within 10 %).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
FLEXRT = [sys.executable, "-m", "flexrt"]
AXES = ("I", "J", "K", "MgL")


def _run(args: list[str], log: Path) -> int:
    print("$ flexrt " + " ".join(args[3:]), flush=True)
    with open(log, "w") as f:
        return subprocess.run(args, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT).returncode


def _mgl(plant: dict[str, Any]) -> float:
    return float(plant["M"]) * float(plant["g"]) * float(plant["L"])


def truth(plant: dict[str, Any]) -> dict[str, float]:
    """The emulated arm's I, J, K, MgL: the config's nominal model times (1 + perturbation)."""
    p = plant.get("perturbation") or {}
    nominal = {"I": float(plant["I"]), "J": float(plant["J"]), "K": float(plant["K"]), "MgL": _mgl(plant)}
    return {a: nominal[a] * (1.0 + float(p.get(a, 0.0))) for a in AXES}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "commission")
    ap.add_argument("--trials", type=int, default=150)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--pick", nargs="+", default=["max-tv", "2.4"], help="flexrt tune's --pick (default max-tv 2.4)")
    ap.add_argument("--reuse", action="store_true", help="keep an earlier identification in --out (the tune study "
                    "resumes by itself)")
    args = ap.parse_args()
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
        return 1

    code = _run([*FLEXRT, "check", str(tuned_path), "--json"], out / "check.log")
    print(f"check (exit {code}): " + " ".join((out / "check.log").read_text().split())[:300])
    code = _run([*FLEXRT, "sim", str(tuned_path), "--out", str(out / "sim")], out / "sim.log")
    tuned = yaml.safe_load(tuned_path.read_text())
    name = tuned["hil"]["controller"]
    sim = json.loads((out / "sim" / "metrics.json").read_text())["controllers"][name]
    print(f"sim (exit {code}): {name} on the identified model: RMS e1 {1e3 * sim['rms_e1']:.3f} mrad, "
          f"TV {sim['tv_tau']:.3f} N m/s")

    bench = dict(tuned, name="commission-bench")
    bench["plant"] = {**tuned["plant"], "perturbation": {a: true[a] / found[a] - 1.0 for a in AXES}}
    (out / "bench.yaml").write_text(yaml.safe_dump(bench, sort_keys=False))
    code = _run([*FLEXRT, "hil", str(out / "bench.yaml"), "--out", str(out / "hil")], out / "hil.log")
    cmp = json.loads((out / "hil" / "metrics.json").read_text())["comparison"]
    t = json.loads((out / "hil" / "timing.json").read_text())
    rel = cmp["rms_e1_bench"] / sim["rms_e1"] - 1.0
    print(f"hil (exit {code}): RMS e1 bench {1e3 * cmp['rms_e1_bench']:.3f} mrad, offline on the true arm "
          f"{1e3 * cmp['rms_e1_offline']:.3f} mrad; missed {t['missed']} of {t['cycles']}")
    print(f"bench vs the tuned simulation: {100 * rel:+.1f} % (target within 10 %)")
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
