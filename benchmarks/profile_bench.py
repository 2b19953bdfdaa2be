"""The shipped drive profiles on the bench: probe, then two 10 s benches in a row, each against the emulator playing
that drive's published file (issue 8's "Done when").

    PYTHONPATH=. python benchmarks/profile_bench.py [--profiles maxon-epos4 elmo-gold nanotec-c5e technosoft-ipos]
        [--duration 10] [--runs 2] [--out runs/profile-bench] [--set drive.KEY=VALUE ...]
        [--page docs/results/bench.md]

Per profile: a config from ``config/default.yaml`` with ``drive.profile: <config/drives/NAME.yaml>`` plus what only
the profile's user can supply (:data:`USER_KEYS`: the drive's file, here the published one in ``../shared/drives/``,
and the Nanotec's motor torque constant), then

1. ``flexrt probe CONFIG`` against ``flexrt-emulator CONFIG`` on an embedded loopback bus of its own;
2. ``flexrt hil CONFIG --duration D`` ``--runs`` times in a row (the second right after the first: a drive left
   armed or mid-state by the first run fails the second at bring-up).

Prints per profile: probe exit, each run's exit and how it ended, RMS e1 of the bench vs the offline simulation
(the run folder's ``metrics.json``: ``comparison``) and missed samples, and the machine's load. The Technosoft
iPOS (no cyclic synchronous torque, no profile) is probed and run (``flexrt run``) with its file named in
``drive.eds``: both must exit 2 naming the missing CST in one line. Exit 0 when every profile met its
target (probe 0, every run completed, |RMS e1 bench / offline - 1| <= ``--tolerance``), 1 otherwise. ``--page``
writes the table (:func:`profile_table`) as the results page's ``profiles`` block (:mod:`results_page`: date,
commit, machine and load, this command).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flexrt.app.bench.hil import EMULATOR_READY, READY_TIMEOUT  # noqa: E402
from flexrt.app.supervision.processes import Child, child_env  # noqa: E402
from flexrt.bus.loopback import LoopbackServer  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import (  # noqa: E402 - the benchmarks folder is not a package
    block,
    command_line,
    load_average,
    machine,
    publish,
)

DRIVES = ROOT.parent / "shared" / "drives"
CST = "cyclic synchronous torque not supported"
PROFILES = ("maxon-epos4", "elmo-gold", "nanotec-c5e", "technosoft-ipos")
# what the profile cannot know: the drive's file (the user's; here the published one) and the motor's, per drive
# (the default arm: a 1 N m rated motor)
FILES = {"maxon-epos4": "maxon-epos4.eds", "elmo-gold": "elmo-gold.dcf", "nanotec-c5e": "nanotec-c5e.eds",
         "technosoft-ipos": "technosoft-ipos.eds"}
USER_KEYS: dict[str, dict[str, Any]] = {"maxon-epos4": {"eds": str(DRIVES / FILES["maxon-epos4"])},
                                        "elmo-gold": {"eds": str(DRIVES / FILES["elmo-gold"])},
                                        "nanotec-c5e": {"eds": str(DRIVES / FILES["nanotec-c5e"]),
                                                        "torque_constant": 0.1}}
# a drive without a profile (no CST): the file and its identity, link encoder object
NO_PROFILE: dict[str, dict[str, Any]] = {
    "technosoft-ipos": {"eds": str(DRIVES / "technosoft-ipos.eds"), "vendor_id": 0x1A3, "product_code": 0,
                        "link_position": "0x208D:0", "link_resolution": None, "motor_resolution": None}}


@dataclass
class Row:
    profile: str
    probe: int | None = None
    probe_line: str = ""
    runs: list[dict[str, Any]] = field(default_factory=list)


def make_config(name: str, out: Path, sets: list[str]) -> Path:
    """``config/default.yaml`` with the drive profile ``name`` (and its user's keys), written to ``out/NAME.yaml``."""
    data = yaml.safe_load((ROOT / "config" / "default.yaml").read_text())
    data["name"] = f"profile-{name}"
    drive = data.setdefault("drive", {})
    if name in NO_PROFILE:
        drive.update(NO_PROFILE[name])
    else:
        drive["profile"] = os.path.relpath(ROOT / "config" / "drives" / f"{name}.yaml", out)
        drive.update(USER_KEYS.get(name, {}))
    for item in sets:
        key, _, value = item.partition("=")
        *parents, leaf = key.split(".")
        node = data
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = yaml.safe_load(value)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@contextlib.contextmanager
def played(config: Path, out: Path) -> Iterator[str]:
    """``flexrt-emulator CONFIG`` (the config's drive file) on a loopback bus of its own; yields the bus URL."""
    with LoopbackServer(log=out / "probe-bus-server.log") as server:
        emu = Child("emulator", [sys.executable, "-m", "emulator", str(config), "--interface", "remote",
                                 "--channel", server.url], out / "probe-emulator.log")
        emu.ready_line = EMULATOR_READY
        emu.start(child_env())
        try:
            emu.wait_ready(READY_TIMEOUT)
            yield server.url
        finally:
            emu.stop()


def command(args: list[str], url: str, out: Path, name: str) -> tuple[int, list[str]]:
    """``flexrt ARGS --interface remote --channel URL``: exit code and its stderr lines (stdout: ``out/NAME``)."""
    res = subprocess.run([sys.executable, "-m", "flexrt", *args, "--interface", "remote", "--channel", url],
                         capture_output=True, text=True, env=child_env(), timeout=120)
    (out / name).write_text(res.stdout + res.stderr)
    return res.returncode, [s for s in res.stderr.splitlines() if s.strip()]


def probe(config: Path, out: Path, refused: bool) -> tuple[int | None, str]:
    """``flexrt probe`` against the emulator playing the config's drive: exit code and its verdict line. A drive
    that must be refused (``refused``) is also run (``flexrt run``): both must exit 2 naming the missing CST in one
    line."""
    with played(config, out) as url:
        code, lines = command(["probe", str(config)], url, out, "probe.out")
        if not refused:
            return code, lines[-1] if lines else ""
        cst = [s for s in lines if "cyclic synchronous torque not supported" in s]
        run_code, run_lines = command(["run", str(config), "--duration", "1", "--out", str(out / "run")], url,
                                      out, "run.out")
    ok = code == 2 and len(lines) == len(cst) == 1 and run_code == 2 and len(run_lines) == 1 and CST in run_lines[0]
    line = cst[0] if cst else (lines[-1] if lines else "")
    return (code if ok else None), f"{line}; flexrt run: exit {run_code}: {run_lines[-1] if run_lines else ''}"


def hil(config: Path, out: Path, duration: float) -> dict[str, Any]:
    """One ``flexrt hil`` run; its exit, end, RMS e1 bench / offline and missed samples from the run folder."""
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "flexrt", "hil", str(config), "--duration", repr(duration),
                          "--out", str(out)], capture_output=True, text=True, env=child_env(),
                         timeout=duration * 4 + 180)
    (out.parent / f"{out.name}.out").write_text(res.stdout + res.stderr)
    row: dict[str, Any] = {"exit": res.returncode, "wall": time.monotonic() - t0}
    timing = _json(out / "timing.json")
    metrics = _json(out / "metrics.json")
    if timing is not None:
        row["end"] = "completed" if timing.get("completed") else str(timing.get("end") or timing.get("error"))
        row["missed"] = timing.get("missed")
        row["skipped"] = timing.get("skipped_periods")
        row["cycles"] = timing.get("cycles")
    else:
        lines = (res.stderr or res.stdout).strip().splitlines()
        row["end"] = lines[-1] if lines else "no timing.json"
    cmp = (metrics or {}).get("comparison") or {}
    row["rms_bench"] = cmp.get("rms_e1_bench")
    row["rms_offline"] = cmp.get("rms_e1_offline")
    row["rel"] = cmp.get("rms_e1_relative_difference")
    return row


def _json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.exists() else None


def _mrad(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e3:.3f}"


def _mrad_cell(x: float | None) -> str:
    return "-" if x is None else f"{_mrad(x)} mrad"


def _missed(r: dict[str, Any]) -> str:
    if r.get("missed") is None:
        return "-"
    share = f" = {100 * r['missed'] / r['cycles']:.2f} %" if r.get("cycles") else ""
    return f"{r['missed']}{share} ({r.get('skipped')})"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x * 100:+.1f} %"


def profile_table(rows: list[Row]) -> str:
    """One line per run of each profile (a refused profile: one line, its probe's exit and verdict)."""
    lines = ["| profile | probe | run | exit / end | RMS e1 bench | offline | difference | missed (skipped periods) |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        probe_cell = f"{row.probe}" if row.probe is not None else "failed"
        if not row.runs:
            verdict = row.probe_line.replace("|", "\\|")
            lines.append(f"| {row.profile} | {probe_cell}: {verdict} | - | - | - | - | - | - |")
        for i, r in enumerate(row.runs):
            end = str(r["end"]).replace("|", "/")
            lines.append(f"| {row.profile if i == 0 else ''} | {probe_cell if i == 0 else ''} | {i + 1} "
                         f"| {r['exit']} / {end} | {_mrad_cell(r['rms_bench'])} | {_mrad_cell(r['rms_offline'])} "
                         f"| {_pct(r['rel'])} | {_missed(r)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=PROFILES)
    p.add_argument("--duration", type=float, default=10.0, help="seconds of control per run")
    p.add_argument("--runs", type=int, default=2, help="benches in a row per profile")
    p.add_argument("--tolerance", type=float, default=0.10, help="|RMS e1 bench / offline - 1| allowed")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "profile-bench")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config entry of every profile's config (YAML value); repeatable")
    p.add_argument("--page", type=Path, help="write the table into this results page's 'profiles' block")
    args = p.parse_args(argv)
    start = load_average()
    out = args.out.resolve()
    rows: list[Row] = []
    ok = True
    for name in args.profiles:
        folder = out / name
        config = make_config(name, folder, args.set)
        row = Row(name)
        refuse = name in NO_PROFILE
        row.probe, row.probe_line = probe(config, folder, refuse)
        print(f"== {name}: probe exit {row.probe}: {row.probe_line}", flush=True)
        if refuse:
            ok &= row.probe == 2
        else:
            ok &= row.probe == 0
            for i in range(args.runs):
                r = hil(config, folder / f"run{i + 1}", args.duration)
                row.runs.append(r)
                print(f"   run {i + 1}: exit {r['exit']}, {r['end']}; RMS e1 bench {_mrad(r['rms_bench'])} / "
                      f"offline {_mrad(r['rms_offline'])} mrad ({_pct(r['rel'])}), missed {_missed(r)} "
                      f"({r['wall']:.0f} s wall)", flush=True)
                ok &= (r["exit"] == 0 and r["end"] == "completed" and r["rel"] is not None
                       and abs(r["rel"]) <= args.tolerance)
        rows.append(row)
    load = os.getloadavg()
    print(f"\nload average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {args.duration:g} s at 1 kHz per run, "
          f"tolerance {args.tolerance:.0%}")
    table = profile_table(rows)
    print(table)
    (out / "summary.json").write_text(json.dumps([row.__dict__ for row in rows], indent=1))
    if args.page is not None:
        after = (f"{args.duration:g} s at {_rate(out, rows)} per run, {args.runs} in a row per profile; "
                 f"{'every profile met' if ok else 'not every profile met'} its target (probe 0, every run completed, "
                 f"RMS e1 within {100 * args.tolerance:g} % of offline"
                 + ("; the iPOS refused in one line)." if any(n in NO_PROFILE for n in args.profiles) else ")."))
        text = block(table, command_line("benchmarks/profile_bench.py", argv), machine((start, load_average())),
                     after)
        if not publish(args.page, "profiles", text, "profile_bench"):
            return 2
    return 0 if ok else 1


def _rate(out: Path, rows: list[Row]) -> str:
    """The control rate of the profiles' configs (``config/default.yaml``'s unless ``--set rate_hz``)."""
    for row in rows:
        path = out / row.profile / f"{row.profile}.yaml"
        if path.exists():
            return f"{float(yaml.safe_load(path.read_text()).get('rate_hz', 1000.0)) / 1000:g} kHz"
    return "the config's rate"


if __name__ == "__main__":
    sys.exit(main())
