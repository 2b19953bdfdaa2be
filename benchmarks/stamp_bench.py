"""Time-stamped samples on the bench: each stamp source's error against the drive's true latch, and what the
stamps do to the estimate errors and the torque TV, bench against offline (issue 11, item 3).

    PYTHONPATH=. python benchmarks/stamp_bench.py RUN_DIR [RUN_DIR ...]   (grouped by name: <variant>-<i>)
    PYTHONPATH=. python benchmarks/stamp_bench.py --bench 3 [--duration 20] [--out runs/stamp-bench]
        [--variants none,sync_send,sync_echo,none+delay,sync_echo+delay]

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
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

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


def bench(n: int, duration: float, out: Path, variants: list[str]) -> dict[str, list[Path]]:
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--bench", type=int, default=0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", type=Path, default=Path("runs/stamp-bench"))
    ap.add_argument("--variants", default="none,sync_send,sync_echo,none+delay,sync_echo+delay")
    a = ap.parse_args()
    groups: dict[str, list[Path]] = {}
    for r in a.runs:  # run folders named <variant>-<i> (as --bench writes them) are reported by variant
        if completed(r):
            groups.setdefault(r.name.rsplit("-", 1)[0], []).append(r)
    if a.bench:
        groups.update(bench(a.bench, a.duration, a.out, a.variants.split(",")))
    for label, runs in groups.items():
        if runs:
            report(label, runs)


if __name__ == "__main__":
    main()
