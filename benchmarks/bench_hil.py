"""HIL timing benchmark: ``flexrt hil`` at 1 kHz for 20 s and at 2 kHz, timing figures printed.

    PYTHONPATH=. python benchmarks/bench_hil.py [--config config/default.yaml] [--duration 20]
        [--rates 1000 2000] [--deadline-fraction F] [--set SECTION.KEY=VALUE ...] [--out runs/bench-hil]

Prints, per rate: wake lateness and sample-to-command p50 / p99 / p99.9 / max [us], missed %, overruns.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexrt.app.bench.hil import run_hil  # noqa: E402
from flexrt.app.bench.report import describe  # noqa: E402
from flexrt.config import load_config  # noqa: E402


def fmt(s: dict | None) -> str:
    if not s or s.get("p50") is None:
        return "-"
    return f"{s['p50']:8.1f} {s['p99']:8.1f} {s['p999']:8.1f} {s['max']:8.1f}"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of control per rate")
    p.add_argument("--rates", type=float, nargs="+", default=[1000.0, 2000.0])
    p.add_argument("--deadline-fraction", type=float, default=None, help="override supervision.deadline_fraction")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-hil")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config entry (YAML value), e.g. --set realtime.bus_cpu=0; repeatable")
    args = p.parse_args()
    rows = []
    for rate in args.rates:
        data = yaml.safe_load(args.config.read_text())
        data["rate_hz"] = rate
        if args.deadline_fraction is not None:
            data.setdefault("supervision", {})["deadline_fraction"] = args.deadline_fraction
        for item in args.set:
            key, _, value = item.partition("=")
            *parents, leaf = key.split(".")
            node = data
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = yaml.safe_load(value)
        out = args.out / f"{rate:g}Hz"
        out.mkdir(parents=True, exist_ok=True)
        cfg_path = out / "config.yaml"
        cfg_path.write_text(yaml.safe_dump(data, sort_keys=False))
        cfg = load_config(cfg_path)
        deadline = cfg.supervision.deadline_fraction
        print(f"== {rate:g} Hz, {args.duration:g} s, deadline {deadline:g} T -> {out}", flush=True)
        res = run_hil(cfg, cfg_path, out, duration=args.duration, echo_children=False)
        rows.append((rate, res))
    print()
    print(f"{'rate':>6} {'cycles':>7} {'missed %':>9} {'overruns':>8}   wake lateness p50/p99/p99.9/max [us]"
          "      sample-to-command p50/p99/p99.9/max [us]   end")
    for rate, res in rows:
        t = res.timing or {}
        frac = t.get("missed_fraction")
        print(f"{rate:6g} {t.get('cycles', 0):7d} {100 * frac if frac is not None else float('nan'):9.3f} "
              f"{t.get('overruns', 0):8d}   {fmt(t.get('wake_lateness_us'))}   "
              f"{fmt(t.get('sample_to_command_us'))}   {t.get('end')}")
    print()
    for rate, res in rows:
        print(f"{rate:6g} Hz: {describe(res.summary) if res.summary else 'no run folder comparison'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
