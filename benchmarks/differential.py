"""Differential run: a refactoring changes no behaviour. The lockstep bench (the real loop, the real control step
and the real emulated drive on python-can's virtual bus, an injected clock) and the offline simulation of shipped
configs, at another commit and at this checkout, compared array by array.

    python benchmarks/differential.py --against REV [--duration 2] [--keep DIR]

REV is checked out into a temporary git worktree and run there by the same Python (its own code on its own
``sys.path``). Every array of ``records.npz``, ``plant.npz`` and the simulation trace must be identical; the only
arrays allowed to differ are the host's own time stamps and timings (:data:`HOST_TIMING`), which differ between two
runs of the same commit too. Exit 0 when nothing else differs, 1 otherwise.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("config/default.yaml", "config/two_encoder.yaml")
HOST_TIMING = {"sample_to_command_us", "compute_us", "sync_echo"}  # host clock readings: differ run to run
FILES = ("records.npz", "plant.npz", "sim.npz")

# Run inside the checkout under test (its cwd): the lockstep helpers moved once (tests.app -> tests.support).
RUNNER = r"""
import sys
from pathlib import Path
import numpy as np
sys.path.insert(0, ".")
try:
    from tests.support.benchsim import run_lockstep, sync_bench
except ImportError:
    from tests.app.test_bench_equals_sim import run_lockstep, sync_bench
from flexrt.config import load_config
from flexrt.sim.closed_loop import simulate
out, duration = Path(sys.argv[1]), float(sys.argv[2])
for config in sys.argv[3:]:
    cfg = sync_bench(load_config(Path(config)), duration)
    d = out / Path(config).stem
    d.mkdir(parents=True, exist_ok=True)
    run_lockstep(cfg, d)
    np.savez(d / "sim.npz", **simulate(cfg, cfg.hil.controller, duration=duration).data)
"""


def run(checkout: Path, out: Path, duration: float) -> None:
    env = {**os.environ, "PYTHONPATH": str(checkout), "OPENBLAS_NUM_THREADS": "1"}
    subprocess.run([sys.executable, "-c", RUNNER, str(out), str(duration), *CONFIGS], cwd=checkout, env=env,
                   check=True, stdout=subprocess.DEVNULL)


def compare(a: Path, b: Path) -> int:
    """Print each file's differing arrays; return how many differ beyond the host's timing."""
    bad = 0
    for config in CONFIGS:
        for name in FILES:
            x, y = np.load(a / Path(config).stem / name), np.load(b / Path(config).stem / name)
            keys = sorted(set(x.files) | set(y.files))
            diff = [k for k in keys if k not in x.files or k not in y.files
                    or not np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind in "fc")]
            real = [k for k in diff if k not in HOST_TIMING]
            bad += len(real)
            print(f"  {Path(config).stem}/{name}: {len(keys)} arrays, identical but host timing {sorted(diff) or '-'}"
                  if not real else f"  {Path(config).stem}/{name}: DIFFERENT {real}")
    return bad


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--against", required=True, help="the commit to compare this checkout with")
    p.add_argument("--duration", type=float, default=2.0, help="[s] of control per lockstep bench")
    p.add_argument("--keep", type=Path, help="keep the runs in this folder")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp)
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(tree), args.against], cwd=ROOT, check=True)
        try:
            run(tree, out / "before", args.duration)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False)
        run(ROOT, out / "after", args.duration)
        print(f"{args.against} against this checkout, {args.duration:g} s lockstep benches of {', '.join(CONFIGS)}:")
        bad = compare(out / "before", out / "after")
    print("no behaviour change" if bad == 0 else f"{bad} arrays differ")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
