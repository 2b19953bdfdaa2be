"""HIL timing benchmark: ``flexrt hil`` at 1 kHz for 20 s and at 2 kHz, timing figures printed.

    PYTHONPATH=. python benchmarks/bench_hil.py [--config config/default.yaml] [--duration 20]
        [--rates 1000 2000] [--runs 1] [--deadline-fraction F] [--set SECTION.KEY=VALUE ...] [--out runs/bench-hil]
        [--page docs/results/bench.md]

Prints, per run: wake lateness and sample-to-command p50 / p99 / p99.9 / max [us], missed %, overruns, and the
RMS tracking error against the offline simulation of the same run. With ``--runs N`` each rate runs N times, and
a summary table gives each rate's ranges over its runs; ``--page`` writes that table into the results page's
``timing`` block (:mod:`results_page`: date, commit, machine and load, this command).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexrt.app.bench.hil import run_hil  # noqa: E402
from flexrt.app.bench.report import describe  # noqa: E402
from flexrt.config import load_config  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import (  # noqa: E402
    block,
    command_line,
    load_average,
    machine,
    preflight,
    publish,
)


def fmt(s: dict | None) -> str:
    if not s or s.get("p50") is None:
        return "-"
    return f"{s['p50']:8.1f} {s['p99']:8.1f} {s['p999']:8.1f} {s['max']:8.1f}"


def _range(values: list[float], digits: int = 0, signed: bool = False) -> str:
    """``lo to hi`` of the finite values (one value: itself; none: -); ``signed``: with their signs."""
    v = sorted(x for x in values if x is not None and math.isfinite(x))
    if not v:
        return "-"
    fmt = f"{{:{'+' if signed else ''}.{digits}f}}"
    lo, hi = fmt.format(v[0]), fmt.format(v[-1])
    return lo if lo == hi else f"{lo} to {hi}"


def summary_table(rows: list[tuple[float, Any]], duration: float) -> tuple[str, str]:
    """One line per rate, each cell the range over that rate's runs (p50 / p99 in us); and the lines that say how
    each run that did not complete ended."""
    lines = ["| rate | runs | completed | missed | wake lateness p50 / p99 [us] | sample-to-command p50 / p99 [us] "
             "| RMS e1 vs offline |", "|---|---|---|---|---|---|---|"]
    ends: list[str] = []
    for rate in dict.fromkeys(r for r, _ in rows):
        runs = [res for r, res in rows if r == rate]
        timing = [res.timing or {} for res in runs]
        done = sum(1 for t in timing if t.get("completed"))
        ends += [f"- {rate / 1000:g} kHz run {i + 1}: {t.get('end')}" for i, t in enumerate(timing)
                 if not t.get("completed")]
        completed = f"{done} of {len(runs)}"

        def pct(key: str, tl: list[dict[str, Any]] = timing) -> tuple[list[Any], list[Any]]:
            return [(t.get(key) or {}).get("p50") for t in tl], [(t.get(key) or {}).get("p99") for t in tl]

        wake, s2c = pct("wake_lateness_us"), pct("sample_to_command_us")
        missed = [100 * t["missed_fraction"] for t in timing if t.get("missed_fraction") is not None]
        rel = [100 * res.summary["rms_e1_relative_difference"] for res in runs
               if res.summary and res.summary.get("rms_e1_relative_difference") is not None]
        lines.append(f"| {rate / 1000:g} kHz, {duration:g} s | {len(runs)} | {completed} | {_range(missed, 3)} % "
                     f"| {_range(wake[0])} / {_range(wake[1])} | {_range(s2c[0])} / {_range(s2c[1])} "
                     f"| {_range(rel, 1, signed=True)} % |")
    return "\n".join(lines), ("Runs that did not complete, and how they ended:\n\n" + "\n".join(ends)) if ends else ""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of control per rate")
    p.add_argument("--rates", type=float, nargs="+", default=[1000.0, 2000.0])
    p.add_argument("--runs", type=int, default=1, help="benches per rate")
    p.add_argument("--page", type=Path, help="write the summary into this results page's 'timing' block")
    p.add_argument("--deadline-fraction", type=float, default=None, help="override supervision.deadline_fraction")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-hil")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config entry (YAML value), e.g. --set realtime.bus_cpu=0; repeatable")
    args = p.parse_args()
    if args.page is not None and not preflight(args.page, "timing", "bench_hil"):
        return 2
    rows = []
    start = load_average()
    for rate, run in ((r, n) for r in args.rates for n in range(args.runs)):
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
        out = args.out / (f"{rate:g}Hz" + (f"-{run + 1}" if args.runs > 1 else ""))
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
    table, ends = summary_table(rows, args.duration)
    print()
    print(table)
    print(ends)
    if args.page is not None:
        text = block(table, command_line("benchmarks/bench_hil.py", sys.argv[1:]), machine((start, load_average())),
                     ends)
        if not publish(args.page, "timing", text, "bench_hil"):
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
