"""Design study of the two-encoder controller (design E): a seeded random search around design A's law.

    python benchmarks/two_encoder_study.py [--config config/default.yaml] [--trials 60] [--seed 1]
                                           [--base design_e] [--show]

Every candidate is the config's ``--base`` controller (``observer.measure: [link, motor]``) with kappa, the
observer's Butterworth radius, the torque low-pass and the command filter's wn drawn log-uniformly around it; the
law's k stay design A's. All four are continuous-time figures, so a candidate is the same design at every rate
(the ZOH and the pole placement redo the discrete gains). Judged, cheapest first, a candidate is dropped at its
first failure:

1. ``flexrt check`` at 500 Hz, 1 kHz and 2 kHz: observer and sampled loop stable, nominal and every corner;
2. the tuning trial at the config's rate (P15 + the 16 +/-15 % corners, CAN timing, 2^17 counts on both
   encoders): stable on all 17, RMS e1 no worse than design A's on each, torque TV on P15 <= 2.5 N m/s.

Prints every candidate's figures and, of those that pass, the one with the lowest RMS e1 on P15. ``--show``:
only the base controller's figures. The first design E (kappa 0.085, radius 380, low-pass 330, wn 800, design A's
k) came from this study; the current one, with the law's k searched too and one design per rate, comes from
``benchmarks/rate_redesign.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flexrt.config import ObserverDesignConfig, RunConfig, load_config, validate  # noqa: E402
from flexrt.config.sections import ControllerConfig  # noqa: E402
from flexrt.sim.stability import check_controller  # noqa: E402
from flexrt.sim.trial import run_trial  # noqa: E402

RATES = (500, 1000, 2000)
TV_MAX = 2.5  # [N m/s] on P15


def candidate(cc: ControllerConfig, kappa: float, radius: float, lowpass: float, wn: float) -> ControllerConfig:
    o = cc.observer
    design = ObserverDesignConfig(pattern="butterworth", radius=radius)
    return dataclasses.replace(cc, kappa=kappa, torque_lowpass=lowpass, filter=dataclasses.replace(cc.filter, wn=wn),
                               observer=dataclasses.replace(o, design=design, gains=None))


def with_controller(cfg: RunConfig, name: str, cc: ControllerConfig, rate: int) -> RunConfig:
    return validate(dataclasses.replace(cfg, rate_hz=rate, controllers={**cfg.controllers, name: cc}))


def judge(cfg: RunConfig, name: str, cc: ControllerConfig, reference: np.ndarray,
          full: bool = False) -> dict[str, Any]:
    """The candidate's figures, stopping at its first failure (``full``: every figure, and the per-plant RMS e1)."""
    out: dict[str, Any] = {"pass": False}
    for rate in RATES:
        c = check_controller(with_controller(cfg, name, cc, rate), name, compiled=True)
        out[f"check_{rate}"] = (round(c["observer_radius"], 4), round(c["closed_loop_radius"]["nominal"], 4),
                                round(c["closed_loop_radius"]["worst_corner"], 4))
        if not c["stable"]:
            out.setdefault("fail", f"check at {rate} Hz")
            if not full:
                return out
    tr = run_trial(with_controller(cfg, name, cc, cfg.rate_hz), name)
    e1 = tr.rms_e1 * 1e3
    out.update(e1=float(e1[0]), tv=float(tr.tv[0]), worst_e1=float(np.nanmax(e1)) if tr.all_stable else np.inf,
               ratio=float(np.nanmax(e1 / reference)) if tr.all_stable else np.inf)
    if full:
        out["per_plant_e1"] = [round(float(v), 3) for v in e1]
        out["per_plant_ratio"] = [round(float(v), 3) for v in e1 / reference]
    if "fail" in out:
        pass
    elif not tr.all_stable:
        out["fail"] = "a plant diverged"
    elif out["ratio"] > 1.0:
        out["fail"] = "worse than design A on a plant"
    elif out["tv"] > TV_MAX:
        out["fail"] = "TV"
    else:
        out["pass"] = True
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="config/default.yaml")
    ap.add_argument("--base", default="design_e")
    ap.add_argument("--reference", default="design_a")
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--show", action="store_true")
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    cfg = load_config(args.config)
    ref = run_trial(cfg, args.reference).rms_e1 * 1e3
    print(f"{args.reference}: P15 {ref[0]:.3f} mrad, corners {ref[1:].min():.3f}-{ref[1:].max():.3f} mrad "
          f"{[round(float(v), 3) for v in ref]}", flush=True)
    base = cfg.controllers[args.base]
    assert base.observer.design is not None
    b = (base.kappa, base.observer.design.radius, base.torque_lowpass or 1000.0, base.filter.wn)
    res = judge(cfg, args.base, base, ref, full=args.show)
    print(f"{args.base}: kappa {b[0]:g} radius {b[1]:g} lowpass {b[2]:g} wn {b[3]:g} -> {res}", flush=True)
    if args.show:
        return 0
    rng = np.random.default_rng(args.seed)
    best: tuple[float, tuple[float, ...]] | None = None
    spans = ((0.3, 2.0), (0.8, 1.4), (0.7, 1.4), (0.6, 1.8))  # factors on (kappa, radius, lowpass, wn)
    for i in range(args.trials):
        p = tuple(v * float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for v, (lo, hi) in zip(b, spans, strict=True))
        res = judge(cfg, args.base, candidate(base, *p), ref)
        print(f"{i:3d} kappa {p[0]:.4g} radius {p[1]:.1f} lowpass {p[2]:.1f} wn {p[3]:.1f} -> {res}", flush=True)
        if res["pass"] and (best is None or res["e1"] < best[0]):
            best = (res["e1"], p)
    print("best:", "none passed" if best is None else
          f"kappa {best[1][0]:.4g} radius {best[1][1]:.1f} lowpass {best[1][2]:.1f} wn {best[1][3]:.1f}: "
          f"P15 {best[0]:.3f} mrad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
