"""Every shipped design's margins beside its tracking: the table of docs/design.md "Margins".

    python benchmarks/robust_designs.py [CONFIG:CONTROLLER ...] [--monte-carlo 200] [--json]

Default: design A, design E and the two robust designs at each rate (config/default.yaml at 1 kHz,
config/two_encoder_500hz.yaml and config/two_encoder_2khz.yaml). Per design, at its config's rate and CAN timing:

- R1-R5 of the config's ``margins:`` section (:func:`flexrt.sim.robustness.requirements`), met or missed;
- on the true plant (P15): the stable torque-gain range and the delay margin of the linearised loop
  (:func:`flexrt.sim.margins.margins`), and the least-damped mode over the +/-15 % corners;
- the tuning trial (P15 and the 16 +/-15 % corners, :func:`flexrt.sim.trial.run_trial`): RMS e1 on P15 and at the
  worst corner, torque TV on P15, every plant stable by :mod:`flexrt.sim.instability`;
- the Monte Carlo (``flexrt sim --monte-carlo N --spread 0.15``, seed 1): fraction stable, RMS e1 p50 and max.

Prints a Markdown table with the command, date, commit and host.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from margins_table import provenance  # noqa: E402

from flexrt.config import RunConfig, load_config  # noqa: E402
from flexrt.model.build import true_params  # noqa: E402
from flexrt.sim.linearloop import linear_controller, linear_loop  # noqa: E402
from flexrt.sim.margins import margins  # noqa: E402
from flexrt.sim.margins_report import controller_margins  # noqa: E402
from flexrt.sim.montecarlo import run_monte_carlo  # noqa: E402
from flexrt.sim.robustness import requirements  # noqa: E402
from flexrt.sim.trial import run_trial  # noqa: E402

DEFAULT = [f"config/{c}.yaml:{n}" for c in ("default", "two_encoder_500hz", "two_encoder_2khz")
           for n in ("design_a", "design_e", "robust_link", "robust_dual")]


def only(cfg: RunConfig, name: str) -> RunConfig:
    """The config with controller ``name`` alone (the Monte Carlo runs every controller of its config)."""
    import dataclasses

    return dataclasses.replace(cfg, controllers={name: cfg.controllers[name]},
                               hil=dataclasses.replace(cfg.hil, controller=name))


def figures(cfg: RunConfig, name: str, mc: int) -> dict[str, Any]:
    ctrl = linear_controller(cfg, name)
    req = requirements(cfg, name, ctrl=ctrl)
    gain = cfg.plant.torque_gain
    delay = float(cfg.plant.delay_periods if cfg.plant.delay_periods is not None else cfg.sensing.delay_periods)
    true = margins(linear_loop(cfg, name, true_params(cfg), ctrl), gain, delay)
    least = controller_margins(cfg, name)["margins"]["least_damped_corner"]
    tr = run_trial(cfg, name)
    out: dict[str, Any] = {
        "rate": cfg.rate_hz, "missed": [r.name for r in req if not r.met],
        "gain_db": true["gain_db"], "delay_margin": true["delay_margin"], "least_damped": least,
        "rms_p15": float(tr.rms_e1[0]) * 1e3, "rms_worst": tr.worst_rms_e1 * 1e3, "tv": float(tr.tv[0]),
        "trial_stable": tr.all_stable}
    if mc:
        summary, _, _ = run_monte_carlo(only(cfg, name), mc, 0.15, 1, show_progress=False)
        s = summary["controllers"][name]
        out["mc"] = {"fraction_stable": s["fraction_stable"], "p50": s["rms_e1"]["p50"], "max": s["rms_e1"]["max"]}
    return out


def _db(v: Any) -> str:
    return "none" if v is None or isinstance(v, str) or abs(v) == float("inf") else f"{v:+.2f}"


def markdown(rows: dict[str, dict[str, Any]]) -> str:
    head = ("| design | rate | R1-R5 missed | gain margin down / up [dB] | delay margin [periods] | least-damped mode "
            "(corners) | RMS e1 P15 / worst corner [mrad] | TV P15 [N m/s] | Monte Carlo: stable, p50 / max [mrad] |")
    lines = [head, "|" + "---|" * 9]
    for key, f in rows.items():
        g = f["gain_db"] or [None, None]
        ld = f["least_damped"]
        mc = f.get("mc")
        mcs = (f"{100 * mc['fraction_stable']:.1f} %, {1e3 * mc['p50']:.3f} / {1e3 * mc['max']:.3f}"
               if mc and mc["p50"] is not None else "-")
        dm = f["delay_margin"]
        lines.append(f"| {key} | {f['rate']:g} Hz | {' '.join(f['missed']) or 'none'} | {_db(g[0])} / {_db(g[1])} | "
                     f"{dm:.2f} | {ld['frequency_hz']:.1f} Hz, zeta {ld['damping']:.3f} | "
                     f"{f['rms_p15']:.3f} / {f['rms_worst']:.3f} | {f['tv']:.2f} | {mcs} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("designs", nargs="*", default=DEFAULT, help="CONFIG:CONTROLLER")
    ap.add_argument("--monte-carlo", type=int, default=200, metavar="N")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = {}
    for item in args.designs:
        path, name = item.rsplit(":", 1)
        t0 = time.perf_counter()
        rows[f"{Path(path).name} {name}"] = figures(load_config(ROOT / path), name, args.monte_carlo)
        print(f"{item}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
    else:
        print("\n".join(provenance(sys.argv[1:], "benchmarks/robust_designs.py")))
        print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
