"""One long gap, or bursts of lost samples, against the shipped designs in lockstep: how often a run stops.

    python benchmarks/gap_scan.py [--designs design_a robust_link ...] [--starts 10 32 200] [--longest 130]
    python benchmarks/gap_scan.py --bursts 0.28 8 [--seeds 8]
    python benchmarks/gap_scan.py --limit 1e9     # the size rule off: the placed gains where they are kicks

The lockstep rig (the real loop, step and emulated drive, an injected clock; ``tests/support/rig.py``) with
``supervision.max_missed`` 200, no following-error stop and the drive's SYNC watchdog at 200 periods, so that what
ends a run is the design, not a watchdog. Default: one gap of n = 2 .. ``--longest`` unanswered SYNCs beginning
at each of ``--starts`` (SYNC 10: before the arm moves; 32: the start-up transient; 200: steady motion), one 0.4 s
run each; prints per design how many stopped and at which (start, n). First, per design, the gap lengths whose
observer correction keeps the regular gains (:func:`flexrt.control.ilodesign.gap_gains`: aliased, or a placed gain
more than ``GAP_GAIN_LIMIT`` times the regular one) and the largest placed gain's size relative to the regular.

``--bursts SHARE MEAN``: instead, ``--seeds`` 2 s runs each losing about SHARE of the samples in bursts of geometric
length MEAN (:func:`tests.support.rig.bursts`); prints how many completed and what stopped the others.
``--limit X``: ``GAP_GAIN_LIMIT`` set to X for the run (the rule off with a large X).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import flexrt.control.ilodesign as ilodesign  # noqa: E402
from flexrt.config import RunConfig, load_config  # noqa: E402
from flexrt.control.ilodesign import error_gain, gain_size, gap_gains  # noqa: E402
from flexrt.control.runtime import build_control_step, observer_gains  # noqa: E402
from flexrt.model.build import nominal_params  # noqa: E402
from tests.support.rig import bursts, run_with_losses  # noqa: E402 - the lockstep rig the tests use

CONFIGS = {"design_a": "default.yaml", "robust_link": "default.yaml", "design_e": "two_encoder.yaml",
           "robust_dual": "two_encoder.yaml"}


def config(controller: str) -> RunConfig:
    base = load_config(ROOT / "config" / CONFIGS[controller])
    return dataclasses.replace(base, hil=dataclasses.replace(base.hil, controller=controller),
                               supervision=dataclasses.replace(base.supervision, max_missed=200,
                                                               max_following_error=None),
                               emulator=dataclasses.replace(base.emulator, sync_timeout_periods=200))


def sizes(cfg: RunConfig, controller: str, longest: int) -> tuple[list[int], float]:
    """The gap lengths 1 .. ``longest`` that keep the regular gains, and the largest placed gain's size over the
    regular one's."""
    params, T = nominal_params(cfg), cfg.period
    c = params.coefficients()
    g = observer_gains(cfg.controllers[controller], params, T)
    K0, w = error_gain(c, T, g)

    def size(a: object) -> float:
        return gain_size(error_gain(c, T, a)[0], w)  # type: ignore[arg-type]

    after = gap_gains(c, T, g, longest)
    kept = [n for n, a in enumerate(after) if n and a is g]
    return kept, max(size(a) for a in after) / gain_size(K0, w)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--designs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    p.add_argument("--starts", type=int, nargs="+", default=[10, 32, 200])
    p.add_argument("--longest", type=int, default=130)
    p.add_argument("--bursts", type=float, nargs=2, metavar=("SHARE", "MEAN"))
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--limit", type=float, help="GAP_GAIN_LIMIT for this run")
    args = p.parse_args()
    if args.limit is not None:
        ilodesign.GAP_GAIN_LIMIT = args.limit
    for controller in args.designs:
        cfg = config(controller)
        step = build_control_step(cfg, controller)
        if args.bursts:
            share, mean = args.bursts
            runs = [run_with_losses(cfg, step, 2.0, bursts(share, mean, seed)) for seed in range(args.seeds)]
            stops = sorted({r.reason.split(" at t = ")[0] for r in runs if not r.completed})
            print(f"{controller}: {sum(r.completed for r in runs)} of {args.seeds} completed with {100 * share:g} % "
                  f"lost in bursts of {mean:g}" + (f"; stops: {'; '.join(stops)}" if stops else ""), flush=True)
            continue
        kept, largest = sizes(cfg, controller, 50)
        print(f"{controller}: regular gains after gaps of {kept}; largest placed gain {largest:.2f} x the regular",
              flush=True)
        stopped: dict[int, list[int]] = {}
        total = 0
        for start in args.starts:
            for n in range(2, args.longest + 1):
                total += 1
                if not run_with_losses(cfg, step, 0.4, range(start, start + n)).completed:
                    stopped.setdefault(start, []).append(n)
        where = "; ".join(f"start {s}: n = {_ranges(ns)}" for s, ns in stopped.items())
        print(f"{controller}: {sum(map(len, stopped.values()))} of {total} runs stopped" + (f" ({where})" if where
                                                                                            else ""), flush=True)
    return 0


def _ranges(ns: list[int]) -> str:
    out, first = [], ns[0]
    for a, b in zip(ns, [*ns[1:], None], strict=True):
        if b != a + 1:
            out.append(f"{first}" if first == a else f"{first}-{a}")
            first = b  # type: ignore[assignment]
    return ", ".join(out)


if __name__ == "__main__":
    sys.exit(main())
