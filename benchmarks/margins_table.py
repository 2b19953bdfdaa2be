"""The margins issue's table, reproduced through the true-plant options: each controller as shipped, only the arm,
drive or sensing changed.

    python benchmarks/margins_table.py [--config config/default.yaml] [--controllers design_a,design_e,smc]
                                       [--simulated-limits smc] [--json]
    python benchmarks/margins_table.py --shipped [--page docs/results/designs.md]

Every row is computed with flexrt's own API, on the config's true plant (P15 in config/default.yaml) at its rate and
CAN timing:

- the benchmark: ``flexrt sim``'s run (:func:`flexrt.sim.closed_loop.simulate`, :func:`flexrt.sim.metrics.trace_metrics`
  over the metrics window) with its RMS e1, torque TV, unstable verdict (:mod:`flexrt.sim.instability`) and the
  share of the judged samples with the torque at the drive's clamp;
- the margins of the linearised loop on the true plant (:func:`flexrt.sim.margins.margins`, as ``flexrt check``
  reports them): the stable torque-gain range (factor and dB) and the largest true delay; and the least-damped
  closed-loop mode over the 16 +/-15 % corners (:func:`flexrt.sim.margins_report.controller_margins`' figure);
- the simulated departures, each ``flexrt sim``'s run with one option of ``plant:`` / ``drive:`` changed: a true
  delay of 2 periods, a torque gain of 0.5 and 1.3, a motor-side drive-train mode at 3x the joint's frequency
  (zeta 0.02, half of J beyond its spring; the "joint frequency" is the nominal free-free sqrt(K (1/I + 1/J)),
  38.6 Hz), and coarse encoders (link 2^14, motor 4096 counts/rev) with 2 counts of noise on each.

A linearisation leaves out the sliding mode's switching term, so its margins are no verdict for it: for the
controllers of ``--simulated-limits`` (default smc) the table also gives the simulated limits, the torque gains
and the true delay at which the benchmark run turns unstable by :mod:`flexrt.sim.instability` (a grid outwards from
the design, then bisection to :data:`LIMIT_TOL`), marked "(simulated)".

Prints a Markdown table and the command, date, commit and host it was computed with. The test
(tests/sim/test_margins_table.py) checks a few key rows through this module's functions.

``--shipped`` (implied by ``--page``) prints the condensed table of the shipped designs instead (default
:data:`SHIPPED` of the config, at its rate on its true plant): R1-R5 of the config's ``margins:`` section
(:func:`flexrt.sim.robustness.requirements`), the linearised loop's gain and delay margins on the true plant, the
tuning trial's (:func:`flexrt.sim.trial.run_trial`) worst RMS e1 over the 16 +/-15 % corners and the torque TV on
the true plant. ``--page`` writes it as the results page's ``margins`` block (:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import datetime
import json
import math
import os
import platform
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from flexrt.config import RunConfig, load_config, validate  # noqa: E402
from flexrt.config.trueplant import ModeConfig  # noqa: E402
from flexrt.model.build import mode, nominal_params, true_params  # noqa: E402
from flexrt.model.plant import joint_frequency  # noqa: E402
from flexrt.sim.closed_loop import simulate  # noqa: E402
from flexrt.sim.instability import drive_clamp, judge  # noqa: E402
from flexrt.sim.linearloop import Controller, linear_controller, linear_loop  # noqa: E402
from flexrt.sim.margins import margins, modes, radius  # noqa: E402
from flexrt.sim.metrics import trace_metrics  # noqa: E402
from flexrt.sim.robustness import requirements  # noqa: E402
from flexrt.sim.trial import corner_factors, run_trial  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import DETERMINISTIC, block, command_line, publish  # noqa: E402

CONTROLLERS = ("design_a", "design_e", "smc")
SPREAD = 0.15  # the corners of the least-damped mode (flexrt check's)
LIMIT_STEP = 1.06  # the simulated limits' grid: gains x1.06 a step, delays +0.25 periods a step
DELAY_STEP = 0.25
LIMIT_TOL = 0.005  # bisection down to 0.5 % of the limit
MAX_GAIN_SCAN = 10.0  # [x] the gain scans stop here (and at 1 / this)
MAX_DELAY_SCAN = 20.0  # [periods]
DRIVE_TRAIN = ModeConfig(frequency_ratio=3.0, damping=0.02, inertia_fraction=0.5)
COARSE = {"link_counts_per_rev": 1 << 14, "motor_counts_per_rev": 4096}
NOISE = 2.0  # [counts] std on each encoder
SHIPPED = ("robust_link", "robust_dual", "design_a", "design_e")  # the condensed table's rows, in this order
LABELS = {"robust_link": "robust_link (link encoder)", "robust_dual": "robust_dual (both encoders)",
          "design_a": "design A (reference)", "design_e": "design E (two encoders, reference)"}


# -- config variants -----------------------------------------------------------------------------------------------

def with_plant(cfg: RunConfig, **plant: Any) -> RunConfig:
    """``cfg`` with ``plant:`` options replaced (validated: a variant is a config ``flexrt sim`` would accept)."""
    return validate(dc.replace(cfg, plant=dc.replace(cfg.plant, **plant)))


def with_drive(cfg: RunConfig, **drive: Any) -> RunConfig:
    return validate(dc.replace(cfg, drive=dc.replace(cfg.drive, **drive)))


VARIANTS: dict[str, tuple[str, Callable[[RunConfig], RunConfig]]] = {
    # key -> (row label, config variant)
    "benchmark": ("RMS e1 on the benchmark", lambda c: c),
    "delay2": ("true delay 2 periods", lambda c: with_plant(c, delay_periods=2.0)),
    "gain0.5": ("torque gain 0.5", lambda c: with_plant(c, torque_gain=0.5)),
    "gain1.3": ("torque gain 1.3", lambda c: with_plant(c, torque_gain=1.3)),
    "drive_train": ("drive-train mode at 3x the joint's frequency, zeta 0.02",
                    lambda c: with_plant(c, drive_train=DRIVE_TRAIN)),
    "encoders": ("link 2^14 + motor 4096 counts/rev, 2 counts noise",
                 lambda c: with_plant(with_drive(c, **COARSE), encoder_noise=NOISE)),
}


# -- simulated rows ------------------------------------------------------------------------------------------------

def sim_figures(cfg: RunConfig, name: str) -> dict[str, Any]:
    """``flexrt sim``'s figures of one run: RMS e1 [rad], torque TV [N m/s], the unstable verdict and its reason,
    the torque's share at the clamp over the judged span, diverged."""
    tr = simulate(cfg, name)
    clamp = drive_clamp(cfg)
    m = trace_metrics(tr, cfg.metrics.window, clamp)
    v = judge(tr["q1"] - tr["r"], tr["u"], tr["t"], cfg.metrics.window, clamp, tr.diverged)
    share = float(v.clamp_share[0])
    return {"rms_e1": m["rms_e1"], "tv_tau": m["tv_tau"], "unstable": m["unstable"],
            "unstable_reason": m["unstable_reason"], "clamp_share": None if math.isnan(share) else share,
            "diverged": tr.diverged, "diverged_at": tr.diverged_at}


def variant_figures(cfg: RunConfig, name: str, key: str) -> dict[str, Any]:
    return sim_figures(VARIANTS[key][1](cfg), name)


def is_unstable(cfg: RunConfig, name: str) -> bool:
    return bool(sim_figures(cfg, name)["unstable"])


def simulated_limit(cfg: RunConfig, name: str, which: str) -> float | None:
    """The torque gain (``which`` "gain_up" / "gain_down") or true delay ("delay") [periods] at which the benchmark
    run turns unstable: a grid outwards from the design (gain 1, the designed delay), then bisection between the
    last stable and the first unstable point to :data:`LIMIT_TOL`. None: the design itself is unstable; inf (or 0)
    when the scan's end is still stable."""
    designed = float(cfg.sensing.delay_periods)

    def run(v: float) -> bool:
        return is_unstable(with_plant(cfg, delay_periods=v) if which == "delay" else with_plant(cfg, torque_gain=v),
                           name)

    if which == "delay":
        start, end = designed, MAX_DELAY_SCAN

        def step(v: float) -> float:
            return v + DELAY_STEP
    else:
        up = which == "gain_up"
        start, end = 1.0, (MAX_GAIN_SCAN if up else 1.0 / MAX_GAIN_SCAN)

        def step(v: float) -> float:
            return v * LIMIT_STEP if up else v / LIMIT_STEP
    if run(start):
        return None
    good = start
    while True:
        bad = step(good)
        if (bad > end) if which != "gain_down" else (bad < end):
            return math.inf if which != "gain_down" else 0.0
        if run(bad):
            break
        good = bad
    while abs(bad - good) > LIMIT_TOL * abs(good):
        mid = 0.5 * (good + bad)
        if run(mid):
            bad = mid
        else:
            good = mid
    return 0.5 * (good + bad)


# -- linear rows ---------------------------------------------------------------------------------------------------

def least_damped_corner(cfg: RunConfig, name: str, ctrl: Controller | None = None) -> dict[str, Any]:
    """The least-damped closed-loop mode over the 16 +/-15 % corners, at the config's torque gain and true delay
    (``flexrt check``'s "least-damped mode over the corners")."""
    ctrl = ctrl or linear_controller(cfg, name)
    gain, delay = _true_gain_delay(cfg)
    best = None
    for c in corner_factors(SPREAD):
        m = modes(linear_loop(cfg, name, nominal_params(cfg).perturbed(*c), ctrl).matrix(gain, delay), cfg.period)[0]
        if best is None or m.damping < best[0].damping:
            best = (m, c)
    assert best is not None
    return {"frequency_hz": best[0].frequency_hz, "damping": best[0].damping,
            "corner": [float(v) for v in best[1]]}


def _true_gain_delay(cfg: RunConfig) -> tuple[float, float]:
    d = cfg.plant.delay_periods
    return cfg.plant.torque_gain, float(d if d is not None else cfg.sensing.delay_periods)


def linear_figures(cfg: RunConfig, name: str) -> dict[str, Any]:
    """The linearised loop's margins on the config's true plant (``flexrt check``'s "true plant" row) and the
    least-damped mode over the corners."""
    ctrl = linear_controller(cfg, name)
    gain, delay = _true_gain_delay(cfg)
    m = margins(linear_loop(cfg, name, true_params(cfg), ctrl), gain, delay)
    train = mode(with_plant(cfg, drive_train=DRIVE_TRAIN), "drive_train")
    with_train = radius(linear_loop(cfg, name, true_params(cfg), ctrl, drive_train=train).matrix(gain, delay))
    return {"true": m, "least_damped_corner": least_damped_corner(cfg, name, ctrl), "drive_train_radius": with_train}


# -- the table -----------------------------------------------------------------------------------------------------

def compute(cfg: RunConfig, names: list[str], limits_for: list[str],
            progress: Callable[[str], None] | None = None) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        t0 = time.perf_counter()
        r: dict[str, Any] = {"linear": linear_figures(cfg, name)}
        for key in VARIANTS:
            r[key] = variant_figures(cfg, name, key)
        if name in limits_for:
            r["simulated"] = {w: simulated_limit(cfg, name, w) for w in ("gain_up", "gain_down", "delay")}
        out[name] = r
        if progress:
            progress(f"{name}: {time.perf_counter() - t0:.1f} s")
    return out


def _db(g: float | None) -> str:
    if g is None:
        return "-"
    if g <= 0.0:
        return "none"
    if math.isinf(g):
        return "none"
    return f"{20 * math.log10(g):+.2f} dB x{g:.3f}"


def _sim_cell(f: dict[str, Any]) -> str:
    if f["diverged"]:
        return f"diverged at {f['diverged_at']:.3f} s"
    s = f"{1e3 * f['rms_e1']:.3g} (TV {f['tv_tau']:.3g})"
    if f["unstable"]:
        s += f", **unstable**: {f['unstable_reason']}"
    elif f["clamp_share"]:
        s += f", clamp {100 * f['clamp_share']:.1f} %"
    return s


def _limit(v: float | None, what: str) -> str:
    if v is None:
        return "unstable as designed"
    if what == "delay":
        return f"{v:.2f}" if math.isfinite(v) else f"> {MAX_DELAY_SCAN:g}"
    return _db(v) if 0.0 < v < math.inf else "none in the scan"


def markdown(cfg: RunConfig, res: dict[str, dict[str, Any]]) -> str:
    names = list(res)
    rows: list[tuple[str, list[str]]] = []

    def lin(name: str) -> dict[str, Any]:
        return res[name]["linear"]["true"]

    rows.append(("RMS e1 on the benchmark [mrad] (torque TV [N m/s])", [_sim_cell(res[n]["benchmark"]) for n in names]))

    def gain_row(i: int, which: str) -> list[str]:
        cells = []
        for n in names:
            g = lin(n)["gain"]
            s = "unstable as designed" if g is None else _db(g[i])
            if "simulated" in res[n]:
                s += f"; {_limit(res[n]['simulated'][which], which)} (simulated)"
            cells.append(s)
        return cells

    rows.append(("upper gain margin (linearised)", gain_row(1, "gain_up")))
    rows.append(("lower gain margin (linearised)", gain_row(0, "gain_down")))
    cells = []
    for n in names:
        d = lin(n)["delay_margin"]
        s = "-" if d is None else (f"{d:.2f}" if math.isfinite(d) else "> 20")
        if "simulated" in res[n]:
            s += f"; {_limit(res[n]['simulated']['delay'], 'delay')} (simulated)"
        cells.append(s)
    rows.append(("delay margin [periods] (linearised)", cells))
    rows.append(("least-damped mode over the +/-15 % corners",
                 [f"{res[n]['linear']['least_damped_corner']['frequency_hz']:.1f} Hz zeta "
                  f"{res[n]['linear']['least_damped_corner']['damping']:.3f}" for n in names]))
    for key in ("delay2", "gain0.5", "gain1.3", "drive_train", "encoders"):
        rows.append((f"{VARIANTS[key][0]}: RMS e1 [mrad] (TV)", [_sim_cell(res[n][key]) for n in names]))
        if key == "drive_train":
            rows.append(("the same drive-train mode: linearised loop's radius on the true plant",
                         [f"{res[n]['linear']['drive_train_radius']:.4f}" for n in names]))
    head = "| | " + " | ".join(names) + " |"
    sep = "|---|" + "---|" * len(names)
    return "\n".join([head, sep, *(f"| {label} | " + " | ".join(c) + " |" for label, c in rows)])


# -- the condensed table of the shipped designs ----------------------------------------------------------------

def shipped_figures(cfg: RunConfig, name: str) -> dict[str, Any]:
    """One row of the condensed table: the requirements missed (of those the config's ``margins:`` turns on), the
    true plant's gain margins [dB] and delay margin [periods] of the linearised loop, the worst RMS e1 [rad] over
    the trial's 16 corners (inf: a plant of the trial unstable) and the torque TV [N m/s] on the true plant."""
    ctrl = linear_controller(cfg, name)
    req = requirements(cfg, name, ctrl=ctrl)
    gain, delay = _true_gain_delay(cfg)
    m = margins(linear_loop(cfg, name, true_params(cfg), ctrl), gain, delay)
    tr = run_trial(cfg, name)
    return {"requirements": len(req), "missed": [r.name for r in req if not r.met], "gain_db": m["gain_db"],
            "delay_margin": m["delay_margin"],
            "worst_corner_rms_e1": float(max(tr.rms_e1[1:])) if tr.all_stable else math.inf,
            "tv_tau": float(tr.tv[0])}


def _sig(v: float, digits: int) -> str:
    """``v`` to ``digits`` significant digits, trailing zeros kept (2.40, 0.634, 140)."""
    return f"{v:#.{digits}g}".rstrip(".")


def _shipped_db(v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "none"
    return ("+" if v > 0 else "") + _sig(v, 2)


def shipped_table(rows: dict[str, dict[str, Any]], rate_hz: float, plant: str, labels: dict[str, str]) -> str:
    """The condensed Markdown table: one line per design of ``rows`` (:func:`shipped_figures`), named by
    ``labels`` (the name itself when absent)."""
    rate = f"{rate_hz / 1000:g} kHz" if rate_hz >= 1000 else f"{rate_hz:g} Hz"
    lines = [f"| design ({rate}, {plant}) | R1-R5 | gain margin down / up | delay margin | worst +/-15 % corner RMS e1 "
             "| TV |", "|---|---|---|---|---|---|"]
    for name, f in rows.items():
        missed = f["missed"]
        verdict = ("met" if not missed else "all five missed" if len(missed) == f["requirements"] == 5
                   else "missed " + " ".join(missed))
        g = f["gain_db"] or [None, None]
        dm = f["delay_margin"]
        delay = "none" if dm is None else (f"{_sig(dm, 3)} periods" if math.isfinite(dm) else "> 20 periods")
        worst = f["worst_corner_rms_e1"]
        corner = f"{_sig(1e3 * worst, 3)} mrad" if math.isfinite(worst) else "a corner unstable"
        lines.append(f"| {labels.get(name, name)} | {verdict} | {_shipped_db(g[0])} / {_shipped_db(g[1])} dB "
                     f"| {delay} | {corner} | {_sig(f['tv_tau'], 3)} N m/s |")
    return "\n".join(lines)


P15 = {"I": 0.15, "J": -0.15, "K": -0.15, "MgL": 0.15}  # the docs' "P15" true plant (config/default.yaml's)


def plant_label(cfg: RunConfig) -> str:
    """The true plant as the docs name it: P15, or its deltas."""
    d = {k: cfg.plant.perturbation.get(k, 0.0) for k in P15}
    if all(math.isclose(d[k], v) for k, v in P15.items()):
        return "P15"
    return " ".join(f"{k} {v:+.0%}" for k, v in d.items())


def provenance(argv: list[str], script: str = "benchmarks/margins_table.py") -> list[str]:
    """The command, date, commit and host lines a results table is printed with."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        commit = (commit or "unknown") + (" (uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return [f"command: python {' '.join([script, *argv])}",
            f"date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
            f"commit: {commit}",
            f"host: {socket.gethostname()} ({platform.platform()}, {os.cpu_count()} CPUs, Python "
            f"{platform.python_version()})"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "config" / "default.yaml"))
    ap.add_argument("--controllers", help=f"comma-separated (default {','.join(CONTROLLERS)}; with --shipped "
                                          f"{','.join(SHIPPED)})")
    ap.add_argument("--simulated-limits", default="smc", help="controllers to scan in simulation ('' for none)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON after the table")
    ap.add_argument("--shipped", action="store_true",
                    help=f"the condensed table of the shipped designs ({','.join(SHIPPED)}; --controllers to change)")
    ap.add_argument("--page", type=Path, help="write the condensed table into this results page's 'margins' block")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    if args.shipped or args.page is not None:
        return shipped_main(cfg, args.controllers or ",".join(SHIPPED), args.page, argv)
    names = [n for n in (args.controllers or ",".join(CONTROLLERS)).split(",") if n]
    limits_for = [n for n in args.simulated_limits.split(",") if n]
    t0 = time.perf_counter()
    res = compute(cfg, names, limits_for, progress=lambda s: print(s, file=sys.stderr, flush=True))
    d = cfg.plant.perturbation
    joint_hz = joint_frequency(nominal_params(cfg)) / (2 * math.pi)
    print(f"Margins of the controllers of {cfg.name} ({Path(args.config).name}): {cfg.rate_hz:g} Hz, true plant "
          f"I {d.get('I', 0):+.0%} J {d.get('J', 0):+.0%} K {d.get('K', 0):+.0%} MgL {d.get('MgL', 0):+.0%}, "
          f"designed delay {cfg.sensing.delay_periods} period(s); each controller as shipped.\n")
    print(markdown(cfg, res))
    print(f"\nSimulated rows: flexrt sim's run ({cfg.duration:g} s, metrics window {list(cfg.metrics.window)}), RMS "
          "e1 and the torque's TV over the window; **unstable** by flexrt.sim.instability with its reason; clamp: "
          "the torque's share at the drive's clamp when not unstable. Linearised rows: the sampled loop on the "
          "true plant about the origin (frictionless, SMC's switching term excluded). Drive-train mode: "
          f"{DRIVE_TRAIN.frequency_ratio * joint_hz:.1f} Hz = {DRIVE_TRAIN.frequency_ratio:g} x the nominal joint's "
          f"free-free {joint_hz:.1f} Hz, inertia fraction "
          f"{DRIVE_TRAIN.inertia_fraction:g}. Simulated limits: grid x{LIMIT_STEP:g} / +{DELAY_STEP:g} periods, "
          f"bisected to {100 * LIMIT_TOL:g} %.\n")
    for line in provenance(argv):
        print(line)
    print(f"wall time: {time.perf_counter() - t0:.0f} s")
    if args.json:
        print(json.dumps(res, indent=1, default=str))
    return 0


def shipped_main(cfg: RunConfig, controllers: str, page: Path | None, argv: list[str]) -> int:
    names = [n for n in controllers.split(",") if n]
    missing = [n for n in names if n not in cfg.controllers]
    if missing:
        print(f"margins_table: no controller {', '.join(missing)} in {cfg.name}", file=sys.stderr)
        return 2
    rows = {}
    for name in names:
        t0 = time.perf_counter()
        rows[name] = shipped_figures(cfg, name)
        print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    table = shipped_table(rows, cfg.rate_hz, plant_label(cfg), LABELS)
    print(table)
    text = block(table, command_line("benchmarks/margins_table.py", argv), DETERMINISTIC)
    if page is not None and not publish(page, "margins", text, "margins_table"):
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
