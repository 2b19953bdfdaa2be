"""Figures of one ``flexrt tune`` trial: the linearised check, and the whole evaluation (the check plus the true
plant and the 16 corner plants, 10 s each at 1 kHz with CAN timing, one vectorised simulation), for design A;
and the trials per minute of a short study in one process (without the report). Medians of ``--repeat`` runs
(the host may be shared: say so with the figures).

    python benchmarks/bench_tune.py [--repeat 3] [--trials 6]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexrt.config import load_config  # noqa: E402
from flexrt.sim.stability import check_controller  # noqa: E402
from flexrt.tune.objective import evaluate  # noqa: E402
from flexrt.tune.study import Job  # noqa: E402
from flexrt.tune.workers import work  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main_bench() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--trials", type=int, default=6, help="trials of the short study (0: skip it)")
    args = ap.parse_args()
    cfg = load_config(ROOT / "config" / "default.yaml")
    check = _timed(lambda: check_controller(cfg, "design_a"), args.repeat)
    print(f"linearised check (17 Jacobians' radii): median {statistics.median(check):.3f} s of {args.repeat}")
    trial = _timed(lambda: evaluate(cfg, "design_a", 0.15, 0.995), args.repeat)
    print(f"one trial, design A (check + 17 plants x 10 s at 1 kHz): median {statistics.median(trial):.2f} s, "
          f"min {min(trial):.2f} s of {args.repeat}")
    if args.trials:
        paper = load_config(ROOT / "config" / "tune-from-paper.yaml")
        with tempfile.TemporaryDirectory() as d:
            job = Job(paper, "paper_delta", "bench", str(Path(d) / "study.log"), args.trials, 1, quiet=True)
            t0 = time.perf_counter()
            ran = work(job)
            wall = time.perf_counter() - t0
        print(f"study of {ran} trials from config/tune-from-paper.yaml (its 6 start designs first), one worker, "
              f"no report: {wall:.1f} s ({60 * ran / wall:.1f} trials/min)")
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
