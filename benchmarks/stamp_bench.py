"""Time-stamped samples on the bench: each stamp source's error against the drive's true latch, and what the
stamps do to the estimate errors and the torque TV, bench against offline (issue 11, item 3).

    PYTHONPATH=. python benchmarks/stamp_bench.py RUN_DIR [RUN_DIR ...]   (grouped by name: <variant>-<i>)
    PYTHONPATH=. python benchmarks/stamp_bench.py --bench 3 [--duration 20] [--out runs/stamp-bench]
        [--variants none,sync_send,sync_echo,none+delay,sync_echo+delay] [--page docs/results/bench.md]

``--bench N`` first runs N benches (``flexrt hil``) of each variant of ``config/default.yaml``, one after the
other: ``sensing.timestamps`` = the variant's name (``drive``: with ``drive.pdo_layout: compact_stamped``), ``+delay``
adding ``emulator.latch_delay: uniform 0-100 us``. A run a host stall ended is run again (at most 3 times); only
completed runs are reported.

Per run it prints, for each stamp source (the loop's clock just before / just after ``bus.send(SYNC)``, the bus
stamp of the SYNC's own echo), the stamp minus the drive's true latch instant (``plant.npz`` ``wall``: the SYNC's
receive stamp on the emulator's ``time.monotonic``, the same clock as the loop's on one host, plus any
``emulator.latch_delay``): mean / std / p99 [us] over the control rows, and the std of the offset error
delta_stamp - delta_true [us] (the grid origin's error included), which is what the observer sees. Then the
bench / offline ratios of rms_err_x2..x4, rms_err_lumped_d, tv_tau and rms_e1 (``metrics.json``). With several
runs of a variant, the median of each figure.

Two tables follow (:func:`source_table`, :func:`ratio_table`): the offset error each stamped variant's step was
told, and each variant's bench / offline ratios; ``--page`` writes both as the results page's ``stamps`` block
(:mod:`results_page`: date, commit, machine and load, this command).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.results_page import (  # noqa: E402
    block,
    command_line,
    load_average,
    machine,
    publish,
)
from benchmarks.stampcheck import SOURCES, stamp_errors  # noqa: E402
from flexrt.config import load_config, to_mapping  # noqa: E402

KEYS = ("rms_err_x2", "rms_err_x3", "rms_err_x4", "rms_err_lumped_d", "tv_tau", "rms_e1")
ATTEMPTS = 3  # runs of a variant's slot until one completes
DELAY = {"kind": "uniform", "low_us": 0.0, "high_us": 100.0, "seed": 7}


def ratios(run: Path) -> dict[str, float]:
    m = json.loads((run / "metrics.json").read_text())
    bench, off = next(iter(m["controllers"].values())), next(iter(m["offline"].values()))
    return {key: bench[key] / off[key] for key in KEYS if bench.get(key) and off.get(key)}


def variant_config(variant: str, folder: Path) -> Path:
    stamps, _, delay = variant.partition("+")
    data = to_mapping(load_config(ROOT / "config" / "default.yaml"))
    data["sensing"]["timestamps"] = stamps
    if stamps == "drive":  # the drive's own stamp 0x1013 rides in TPDO2
        data["drive"]["pdo_layout"] = "compact_stamped"
    if delay:
        data["emulator"]["latch_delay"] = DELAY
    path = folder / f"{variant}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def bench(n: int, duration: float, out: Path, variants: list[str],
          stopped: dict[str, int] | None = None) -> dict[str, list[Path]]:
    """N completed runs of each variant (a slot is given up after :data:`ATTEMPTS` stopped runs); ``stopped``
    counts, per variant, the runs that did not complete."""
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "XDG_RUNTIME_DIR": os.environ.get("XDG_RUNTIME_DIR") or tempfile.mkdtemp()}
    runs: dict[str, list[Path]] = {v: [] for v in variants}
    for i in range(n):
        for v in variants:
            run = out / f"{v}-{i}"
            cfg = variant_config(v, out)
            for _ in range(ATTEMPTS):  # a host stall on this shared VM ends a run by the watchdogs' design
                subprocess.run([sys.executable, "-m", "flexrt", "hil", str(cfg), "--duration", str(duration),
                                "--out", str(run)], check=False, env=env, stdout=subprocess.DEVNULL)
                if completed(run):
                    runs[v].append(run)
                    break
                if stopped is not None:
                    stopped[v] = stopped.get(v, 0) + 1
    return runs


def completed(run: Path) -> bool:
    """The run did its whole duration (timing.json) and has its bench/offline metrics."""
    timing = run / "timing.json"
    return (run / "metrics.json").is_file() and timing.is_file() and bool(json.loads(timing.read_text())["completed"])


def report(label: str, runs: list[Path]) -> None:
    print(f"== {label}: {len(runs)} run(s) {' '.join(r.name for r in runs)}")
    errs = [stamp_errors(r) for r in runs]
    for src in ("true_offset", *SOURCES, "told"):
        vals = [e[src] for e in errs if src in e]
        if vals:
            med = {k: float(np.median([v[k] for v in vals])) for k in ("mean", "std", "iqr_std", "p99", "offset_std")}
            what = {"true_offset": "delta_true (latch - grid)", "told": "offset told - delta_true"}.get(
                src, f"{src} - latch")
            print(f"  {what:28s} mean {med['mean']:8.2f}  std {med['std']:7.2f}  iqr-std {med['iqr_std']:6.2f}  "
                  f"p99 {med['p99']:8.2f} us"
                  + ("" if src == "true_offset" else f"   offset error std {med['offset_std']:6.2f} us"))
    rs = [ratios(r) for r in runs]
    line = "  ".join(f"{k} {np.median([r[k] for r in rs if k in r]):.2f}x" for k in KEYS)
    print(f"  bench/offline (median): {line}")


def label(variant: str) -> str:
    """A variant's row name: its stamp source and whether the extra latch delay is played."""
    stamps, _, delay = variant.partition("+")
    name = {"none": "no stamps", "sync_echo": "`sync_echo` (default)"}.get(stamps, f"`{stamps}`")
    return f"{name}, extra latch delay U(0, 100 us)" if delay else name


WHAT = {"sync_send": "the loop's clock just after `bus.send(SYNC)`",
        "sync_echo": "the bus stamp of the SYNC's own echo (`receive_own_messages`)",
        "drive": "the drive's own 0x1013 stamp of its latch (TPDO2 of `drive.pdo_layout: compact_stamped`)"}


def source_table(errors: dict[str, list[dict[str, dict[str, float]]]]) -> str:
    """Per stamped variant (``errors``: variant -> each run's :func:`stamp_errors`), the error of the offsets its
    step was told against the true ones (``told``): the medians over the runs of its mean, its std and its
    interquartile std (:func:`benchmarks.stampcheck._spread`: the spread without the host's rare stalls)."""
    lines = ["| `sensing.timestamps` | extra latch delay | what it is | runs | offset error the step gets: "
             "mean / std / iqr-std [us] |", "|---|---|---|---|---|"]
    for variant, errs in errors.items():
        stamps, _, delay = variant.partition("+")
        told = [e["told"] for e in errs if "told" in e]
        if stamps == "none" or not told:
            continue
        med = {k: float(np.median([t[k] for t in told])) for k in ("mean", "offset_std", "iqr_std")}
        lines.append(f"| `{stamps}` | {'U(0, 100 us)' if delay else 'none'} | {WHAT.get(stamps, '')} | {len(told)} "
                     f"| {med['mean']:.1f} / {med['offset_std']:.1f} / {med['iqr_std']:.1f} |")
    return "\n".join(lines)


def figures(run: Path) -> dict[str, Any]:
    """A completed run's bench / offline ratios (:func:`ratios`) and its absolute figures: ``bench`` and
    ``offline``, each the controller's metrics."""
    m = json.loads((run / "metrics.json").read_text())
    return {"ratios": ratios(run), "bench": next(iter(m["controllers"].values())),
            "offline": next(iter(m["offline"].values()))}


def ratio_table(groups: dict[str, list[dict[str, Any]]], stopped: dict[str, int] | None = None) -> str:
    """One row per variant (``groups``: variant -> each completed run's :func:`figures`): the medians of the bench
    / offline ratios; torque TV also in N m/s; ``stopped``: runs of the variant a stall ended (not counted)."""
    stopped = stopped or {}
    lines = ["| bench | runs (stopped) | rms_err_x2 | rms_err_x3 | rms_err_x4 | rms_err_lumped_d | torque TV "
             "| RMS e1 |", "|---|---|---|---|---|---|---|---|"]
    for variant, figs in groups.items():
        if not figs:
            lines.append(f"| {label(variant)} | 0 ({stopped.get(variant, 0)}) | - | - | - | - | - | - |")
            continue

        def med(key: str, fs: list[dict[str, Any]] = figs) -> str:
            vals = [f["ratios"][key] for f in fs if key in f["ratios"]]
            return f"{np.median(vals):.2f}x" if vals else "-"

        tv = float(np.median([f["bench"]["tv_tau"] for f in figs]))
        lines.append(f"| {label(variant)} | {len(figs)} ({stopped.get(variant, 0)}) | {med('rms_err_x2')} "
                     f"| {med('rms_err_x3')} | {med('rms_err_x4')} | {med('rms_err_lumped_d')} "
                     f"| {med('tv_tau')} ({tv:.2f} N m/s) | {med('rms_e1')} |")
    return "\n".join(lines)


def offline_line(groups: dict[str, list[dict[str, Any]]]) -> str:
    """The offline run's absolute figures (medians over every run: each run's offline simulation of its config)."""
    off = [f["offline"] for figs in groups.values() for f in figs]
    if not off:
        return "No run completed."

    def med(key: str) -> float:
        return float(np.median([o[key] for o in off if o.get(key) is not None]))

    return (f"Offline (each run's `flexrt sim` of its config; medians): rms_err_x2 {med('rms_err_x2'):.4f} rad/s, "
            f"x4 {med('rms_err_x4'):.4f} rad/s, lumped {med('rms_err_lumped_d'):.2f} rad/s^2, TV "
            f"{med('tv_tau'):.2f} N m/s, RMS e1 {1e3 * med('rms_e1'):.2f} mrad.")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--bench", type=int, default=0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", type=Path, default=Path("runs/stamp-bench"))
    ap.add_argument("--variants", default="none,sync_send,sync_echo,none+delay,sync_echo+delay")
    ap.add_argument("--page", type=Path, help="write the two tables into this results page's 'stamps' block")
    a = ap.parse_args(argv)
    start = load_average()
    groups: dict[str, list[Path]] = {}
    for r in a.runs:  # run folders named <variant>-<i> (as --bench writes them) are reported by variant
        if completed(r):
            groups.setdefault(r.name.rsplit("-", 1)[0], []).append(r)
    stopped: dict[str, int] = {}
    if a.bench:
        groups.update(bench(a.bench, a.duration, a.out, a.variants.split(","), stopped))
    for name, runs in groups.items():
        if runs:
            report(name, runs)
    figs = {v: [figures(r) for r in runs] for v, runs in groups.items()}
    tables = source_table({v: [stamp_errors(r) for r in runs] for v, runs in groups.items()}) + "\n\n" + \
        ratio_table(figs, stopped)
    print()
    print(tables)
    if a.page is not None:
        text = block(tables, command_line("benchmarks/stamp_bench.py", argv), machine((start, load_average())),
                     offline_line(figs))
        if not publish(a.page, "stamps", text, "stamp_bench"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
