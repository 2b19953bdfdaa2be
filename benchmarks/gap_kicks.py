"""The torque kick after a gap, and the shipped designs under random sample loss: why ``supervision.recovery_gap``
is 8 (docs/explanation/freshness.md, "Recovery after a gap").

    python benchmarks/gap_kicks.py [--gaps 1 2 3 4 6 8 12 19] [--loss 0.2 0.3] [--seeds 1 2 3 4]
                                   [--page docs/results/designs.md]

Lockstep with the real emulated drive (``tests/support/rig.py``: the real loop, step and drive on python-can's
virtual bus, an injected clock), each shipped design on its config:

- **kick**: a run whose drive does not answer ``n`` SYNCs in a row from SYNC 1500 on, with the recovery bound off
  (``recovery_step`` 100 N m): the largest command step [mN m] from the sample before the gap to 60 samples after
  it, and the same window's largest step without a gap;
- **loss**: 2 s runs with each SYNC unanswered at random with probability ``--loss`` (numpy's default_rng, each
  seed of ``--seeds``), with ``recovery_gap`` 2 (every gap of 2 or more bounded after, the rule made before the
  observer's gap gains) and the shipped default: how many runs completed.

Prints both tables; ``--page`` writes them as the results page's ``gap-kicks`` block (:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_page import block, command_line, load_average, machine, preflight, publish  # noqa: E402

from flexrt.config import RunConfig, load_config  # noqa: E402
from flexrt.control.runtime import build_control_step  # noqa: E402
from tests.support.rig import run_with_losses  # noqa: E402 - the lockstep rig the tests use

DESIGNS = (("default.yaml", "design_a"), ("default.yaml", "robust_link"), ("two_encoder.yaml", "design_e"),
           ("two_encoder.yaml", "robust_dual"))
GAP_AT = 1500  # the first unanswered SYNC of a kick run (1.5 s in: past the start-up transient)
WINDOW = 60  # samples after the gap whose steps count


def _config(config: str, controller: str, **supervision: object) -> RunConfig:
    cfg = load_config(ROOT / "config" / config)
    return dataclasses.replace(cfg, hil=dataclasses.replace(cfg.hil, controller=controller),
                               supervision=dataclasses.replace(cfg.supervision, **supervision))


def kick(config: str, controller: str, gap: int) -> float:
    """The largest command step [N m] around a gap of ``gap`` unanswered SYNCs, unbounded (0: no gap)."""
    cfg = _config(config, controller, max_missed=40, max_following_error=None, recovery_step=100.0)
    run = run_with_losses(cfg, build_control_step(cfg, controller), (GAP_AT + gap + WINDOW + 50) * cfg.period,
                          range(GAP_AT, GAP_AT + gap))
    i = int(np.flatnonzero(run.k == GAP_AT - 1)[0])
    return float(np.abs(np.diff(run.u[i - 1: i + gap + WINDOW])).max())


def survives(config: str, controller: str, share: float, seed: int, recovery_gap: int | None) -> bool:
    """A 2 s run with each SYNC unanswered at random with probability ``share`` completes."""
    over = {} if recovery_gap is None else {"recovery_gap": recovery_gap}
    cfg = _config(config, controller, **over)
    rng = np.random.default_rng(seed)
    lost = {n for n in range(1, 2200) if rng.random() < share}
    return run_with_losses(cfg, build_control_step(cfg, controller), 2.0, lost).completed


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gaps", type=int, nargs="+", default=[1, 2, 3, 4, 6, 8, 12, 19])
    p.add_argument("--loss", type=float, nargs="+", default=[0.2, 0.3])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    p.add_argument("--page", type=Path, help="write the tables into this results page's 'gap-kicks' block")
    args = p.parse_args(argv)
    if args.page is not None and not preflight(args.page, "gap-kicks", "gap_kicks"):
        return 2
    start = load_average()
    t0 = time.monotonic()
    kicks = ["| design | no gap | " + " | ".join(f"n = {n}" for n in args.gaps) + " |",
             "|---|---|" + "---|" * len(args.gaps)]
    losses = ["| design | " + " | ".join(f"{100 * s:g} % lost, recovery_gap 2 / shipped" for s in args.loss) + " |",
              "|---|" + "---|" * len(args.loss)]
    shipped = load_config(ROOT / "config" / "default.yaml").supervision.recovery_gap
    for config, controller in DESIGNS:
        row = [kick(config, controller, n) for n in [0, *args.gaps]]
        kicks.append(f"| {controller} | " + " | ".join(f"{1e3 * v:.0f}" for v in row) + " |")
        cells = []
        for share in args.loss:
            old = sum(survives(config, controller, share, s, 2) for s in args.seeds)
            new = sum(survives(config, controller, share, s, None) for s in args.seeds)
            cells.append(f"{old} / {new} of {len(args.seeds)}")
        losses.append(f"| {controller} | " + " | ".join(cells) + " |")
        print(kicks[-1], losses[-1], sep="\n", flush=True)
    table = ("Largest command step around a gap of n unanswered SYNCs, recovery bound off [mN m]:\n\n"
             + "\n".join(kicks) + "\n\n"
             + f"Runs of 2 s completed with SYNCs unanswered at random (seeds {', '.join(map(str, args.seeds))}; "
             + f"shipped recovery_gap {shipped}):\n\n" + "\n".join(losses))
    print(table)
    print(f"({time.monotonic() - t0:.0f} s)", file=sys.stderr)
    if args.page is not None:
        text = block(table, command_line("benchmarks/gap_kicks.py", argv), machine((start, load_average())))
        if not publish(args.page, "gap-kicks", text, "gap_kicks"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
