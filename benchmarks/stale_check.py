"""Stale samples and torque kicks of `flexrt hil` runs, checked against the emulator's own plant rows.

    PYTHONPATH=. python benchmarks/stale_check.py RUN_DIR [RUN_DIR ...]
    PYTHONPATH=. python benchmarks/stale_check.py --bench 5 [--duration 20] [--out runs/stale-check]
        [--page docs/results/bench.md]

``--bench N`` first runs N default benches (``flexrt hil config/default.yaml``) one after the other.

Per run it prints:

* **stale used** - control rows whose sample's link count differs from the count the drive latched at the SYNC of
  that row (plant row ``sync = row + 1``: each row sends one SYNC, and the drive steps its plant on every SYNC,
  answered or not); for each such row the age [periods] of the SYNC whose count it does match, if any. A sample
  taken at rest looks the same at any age and cannot be told by count; it cannot do harm either.
* **missed / refused** - rows without a sample; rows with a TPDO refused as an earlier cycle's.
* **unanswered** - SYNCs the drive got to too late to answer (``emulator.reply_deadline_fraction``).
* **rated** - control rows whose command is at the drive's torque limit (the offline run: none).
* **gap steps** - the largest |u_k - u_(k-1)| in the 5 rows after any gap (missed or skipped), against the largest
  step of the offline run over the whole run.

Then a table, one line per run (:func:`stale_table`), with the run's end, missed share, RMS e1, estimate errors
and torque TV against offline and its sample-to-command; ``--page`` writes it as the results page's ``stale`` block
(:mod:`results_page`: date, commit, machine and load, this command).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexrt.config import load_config  # noqa: E402
from flexrt.master.records import FLAG_LATE_FRAME, FLAG_MISSED, FLAG_STOPPING  # noqa: E402
from flexrt.model.build import drive_scaling  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import (  # noqa: E402 - the benchmarks folder is not a package
    block,
    command_line,
    load_average,
    machine,
    publish,
)

AFTER_GAP = 5  # rows after a gap whose torque steps are checked


def check(run: Path) -> dict:
    cfg = load_config(run / "config.yaml")
    scaling = drive_scaling(cfg)
    rec, plant = np.load(run / "records.npz"), np.load(run / "plant.npz")
    n = len(rec["y"])
    counts_at = {int(s): int(c) for s, c in zip(plant["sync"], plant["link_counts"], strict=True)}
    control = (rec["k"] >= 0) & ~(rec["flags"] & FLAG_STOPPING).astype(bool)
    used = control & ~(rec["flags"] & FLAG_MISSED).astype(bool) & np.isfinite(rec["y"])
    stale, ages = [], []
    for i in np.flatnonzero(used):
        latched = counts_at.get(int(i) + 1)
        y = float(rec["y"][i])
        if latched is None or y == scaling.link_rad(latched):
            continue
        stale.append(int(i))
        age = next((a for a in range(1, 50) if (c := counts_at.get(int(i) + 1 - a)) is not None
                    and y == scaling.link_rad(c)), None)
        ages.append(age)
    u = rec["u"]
    limit = scaling.torque_si(scaling.max_torque_permille)
    rated = int(np.sum(control & (np.abs(u) >= limit * 0.999)))
    gaps = np.flatnonzero(control & ((rec["flags"] & FLAG_MISSED).astype(bool) | (rec["skipped"] > 0)))
    du = np.abs(np.diff(u, prepend=u[0]))
    after = sorted({j for g in gaps for j in range(g, min(g + AFTER_GAP + 1, n)) if control[j]})
    gap_step = float(du[after].max()) if after else 0.0
    trace = np.load(run / "trace.npz")
    keys = [k for k in trace.files if k.endswith("_offline/u")]
    offline_step = float(np.abs(np.diff(trace[keys[0]])).max()) if keys else float("nan")
    metrics = json.loads((run / "metrics.json").read_text())
    name = next(iter(metrics["controllers"]))
    bench, off = metrics["controllers"][name], metrics["offline"][name]
    e_bench, e_off = bench["rms_e1"], off["rms_e1"]
    timing = json.loads((run / "timing.json").read_text()) if (run / "timing.json").is_file() else {}
    s2c = timing.get("sample_to_command_us") or {}
    return {"run": str(run), "rows": int(control.sum()), "used": int(used.sum()), "stale_used": len(stale),
            "stale_ages": ages, "missed": int(np.sum(control & (rec["flags"] & FLAG_MISSED).astype(bool))),
            "refused": int(np.sum((rec["flags"] & FLAG_LATE_FRAME).astype(bool))),
            "unanswered": int(plant["meta_unanswered_syncs"]) if "meta_unanswered_syncs" in plant.files else None,
            "rated": rated, "gap_step": gap_step, "offline_max_step": offline_step, "gaps": len(gaps),
            "rms_e1_diff_pct": 100.0 * (e_bench / e_off - 1.0),
            "ratios": {k: bench[k] / off[k] for k in ("rms_err_x2", "rms_err_x4", "rms_err_lumped_d", "tv_tau")
                       if bench.get(k) and off.get(k)},
            "end": "completed" if timing.get("completed") else str(timing.get("end") or "no timing.json"),
            "missed_fraction": timing.get("missed_fraction"), "s2c_p50": s2c.get("p50"), "s2c_p99": s2c.get("p99")}


def stale_table(checks: list[dict]) -> str:
    """One line per run's :func:`check`."""
    lines = ["| run | end | missed | RMS e1 vs offline | estimate errors x2 / x4 / lumped | torque TV | stale used "
             "| at rated torque | largest step after a gap / offline's largest [mN m] "
             "| sample-to-command p50 / p99 [us] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for i, c in enumerate(checks, 1):
        r = c["ratios"]
        est = " / ".join(f"{r[k]:.2f}x" if k in r else "-" for k in ("rms_err_x2", "rms_err_x4", "rms_err_lumped_d"))
        missed = "-" if c["missed_fraction"] is None else f"{100 * c['missed_fraction']:.2f} %"
        s2c = "-" if c["s2c_p50"] is None else f"{c['s2c_p50']:.0f} / {c['s2c_p99']:.0f}"
        tv = f"{r['tv_tau']:.2f}x" if "tv_tau" in r else "-"
        lines.append(f"| {i} | {c['end'].replace('|', '/')} | {missed} | {c['rms_e1_diff_pct']:+.1f} % | {est} "
                     f"| {tv} | {c['stale_used']} of {c['used']} | {c['rated']} "
                     f"| {1e3 * c['gap_step']:.1f} / {1e3 * c['offline_max_step']:.1f} | {s2c} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="*", type=Path)
    p.add_argument("--bench", type=int, default=0, help="first run this many default benches")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "stale-check")
    p.add_argument("--page", type=Path, help="write the table into this results page's 'stale' block")
    args = p.parse_args(argv)
    start = load_average()
    runs = list(args.runs)
    for b in range(args.bench):
        out = args.out / f"bench{b}"
        r = subprocess.run([sys.executable, "-m", "flexrt", "hil", str(args.config), "--duration",
                            str(args.duration), "--out", str(out)], capture_output=True, text=True, cwd=ROOT)
        print(f"bench {b}: exit {r.returncode}: {(r.stdout + r.stderr).strip().splitlines()[-1]}")
        runs.append(out)
    print(f"{'run':<28} {'used':>6} {'stale':>5} {'missed':>6} {'refused':>7} {'unansw':>6} {'rated':>5} "
          f"{'gaps':>4} {'gap step':>9} {'offl step':>9} {'e1 diff':>8}")
    checks = []
    for run in runs:
        try:
            c = check(run)
        except (OSError, KeyError, ValueError) as e:
            print(f"{str(run)[-28:]:<28} unreadable: {e}")
            continue
        checks.append(c)
        print(f"{c['run'][-28:]:<28} {c['used']:>6} {c['stale_used']:>5} {c['missed']:>6} {c['refused']:>7} "
              f"{c['unanswered'] if c['unanswered'] is not None else '-':>6} {c['rated']:>5} {c['gaps']:>4} "
              f"{c['gap_step'] * 1e3:>7.2f}mN {c['offline_max_step'] * 1e3:>7.2f}mN {c['rms_e1_diff_pct']:>+7.1f}%")
        if c["stale_ages"]:
            print(f"    stale rows' ages [periods]: {c['stale_ages'][:20]}")
    table = stale_table(checks)
    print(table)
    if args.page is not None:
        unread = len(runs) - len(checks)
        after = f"{unread} of {len(runs)} run folders unreadable (a bench that wrote none)." if unread else ""
        text = block(table, command_line("benchmarks/stale_check.py", argv), machine((start, load_average())), after)
        if not publish(args.page, "stale", text, "stale_check"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
