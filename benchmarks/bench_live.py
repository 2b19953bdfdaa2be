"""The live view's cost to the loop, and the run's MCAP: interleaved default benches with and without ``--live``.

    python benchmarks/bench_live.py [--pairs 3] [--duration 20] [--dir runs/bench-live] [--page PAGE]
    python benchmarks/bench_live.py --soak 600 [--config config/soak.yaml] [--page PAGE]    # one long bench

Runs ``flexrt hil config/default.yaml --duration D`` ``--pairs`` times each way, alternating: plain, then with
``--live PORT`` and a subscribed third-party client (``tests/support/foxglove/client.js``: @foxglove/ws-protocol
under node, decoding every message; ``scripts/install-test-deps`` installs it). Prints per bench the missed
samples and the sample-to-command p99 (timing.json), and for the live benches the share of the decimated
``/records`` rows the client received from its first one on; then the spread of the plain benches against the
live ones. Last, for the first bench's ``run.mcap``: its size per second of run (zstd chunks) and the time to open
it with the ``mcap`` package (summary only, and every message decoded by ROS 2's CDR decoder).

``--soak S``: one bench of S seconds with ``--live`` and a client instead; every second the controller's and the
recorder's resident memory (VmRSS) and the size of ``run.mcap``: printed each minute, then the RSS change from the
end of the first minute to the end, and the file's growth rate with its largest departure from a straight line.

``--config``: the benches' config instead of ``config/default.yaml`` (``config/soak.yaml``: the default bench
riding out the emulated drive's falls behind, for a soak that measures memory, not the host).
``--page``: the tables go into that results page's ``live`` block (pairs) or ``live-soak`` block (soak)
(:mod:`results_page`).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CLIENT = ROOT / "tests" / "support" / "foxglove" / "client.js"
NODE_MODULES = ROOT / "build" / "foxglove" / "node_modules"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from results_page import block, command_line, load_average, machine, preflight, publish  # noqa: E402

from flexrt.recording.live import decimation  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


BUSY = "another bench is running"


def bench(out: Path, duration: float, live: bool, config: Path, attempts: int = 60) -> dict:
    """One bench (waiting while someone else's holds the machine's bench claim)."""
    for _ in range(attempts):
        row = _bench(out, duration, live, config)
        if not row.pop("busy"):
            return row
        time.sleep(5.0)
    raise SystemExit(f"bench_live: the machine's bench claim stayed taken for {5 * attempts} s")


CONFIG = ROOT / "config" / "default.yaml"


def _bench(out: Path, duration: float, live: bool, config: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), NODE_PATH=str(NODE_MODULES), OPENBLAS_NUM_THREADS="1")
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "flexrt", "hil", str(config), "--duration",
           repr(duration), "--out", str(out)]
    client = None
    if live:
        port = free_port()
        cmd += ["--live", str(port)]
        client = subprocess.Popen(["node", str(CLIENT), f"ws://127.0.0.1:{port}", str(out.with_suffix(".jsonl")),
                                   "--topics", "/records", "--timeout", str(duration + 200)], env=env,
                                  stderr=subprocess.DEVNULL)
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if client is not None:
        try:
            client.wait(None if r.returncode == 0 else 0.1)  # the server's end ends it
        except subprocess.TimeoutExpired:
            client.kill()
            client.wait()
    if BUSY in r.stderr + r.stdout:
        return {"busy": True}
    timing = json.loads((out / "timing.json").read_text()) if (out / "timing.json").exists() else {}
    row = {"busy": False, "live": live, "code": r.returncode, "missed": timing.get("missed"),
           "p99": (timing.get("sample_to_command_us") or {}).get("p99"), "stop": _stop_line(out, r.returncode)}
    if live and r.returncode == 0:
        got = [json.loads(line)["message"]["cycle"] for line in out.with_suffix(".jsonl").read_text().splitlines()]
        with np.load(out / "records.npz") as z:
            cycles = z["cycle"]
        every = decimation(1e-3)
        wanted = int(((cycles % every == 0) & (cycles >= (got[0] if got else 0))).sum())
        row["share"] = len(set(got)) / wanted if wanted else None
    return row


def _stop_line(out: Path, code: int) -> str:
    """What ended a bench that did not complete: the controller's last line, and the emulator's last note."""
    if code == 0:
        return ""
    said = []
    for log in ("controller.log", "emulator.log"):
        lines = [x for x in (out / log).read_text().splitlines() if x.strip()] if (out / log).exists() else []
        if lines:
            said.append(lines[-1].strip())
    return "; ".join(said)


def mcap_figures(path: Path, duration: float) -> str:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t0 = time.perf_counter()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    t_summary = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = 0
    with open(path, "rb") as f:
        for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            n += 1
    t_all = time.perf_counter() - t0
    size = path.stat().st_size
    counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
    return (f"run.mcap of a {duration:g} s bench: {size / 1e6:.2f} MB, {size / duration / 1e3:.0f} kB per second of "
            f"run ({sum(counts.values())} messages: {counts}); opened (summary) in {1e3 * t_summary:.1f} ms, every "
            f"message decoded in {t_all:.2f} s ({n} messages)")


def _vmrss(pid: int | None) -> float:
    """[MB] resident memory of ``pid`` (NaN: gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return float("nan")


def soak(out: Path, duration: float, lines: list[str], config: Path) -> int:
    """One live bench of ``duration`` [s] with a client; appends its per-minute table and summary to ``lines``."""
    import re
    import threading

    env = dict(os.environ, PYTHONPATH=str(ROOT), NODE_PATH=str(NODE_MODULES), OPENBLAS_NUM_THREADS="1")
    shutil.rmtree(out, ignore_errors=True)
    port = free_port()
    client = subprocess.Popen(["node", str(CLIENT), f"ws://127.0.0.1:{port}", str(out.with_suffix(".jsonl")),
                               "--topics", "/records", "--timeout", str(duration + 300)], env=env,
                              stderr=subprocess.DEVNULL)
    proc = subprocess.Popen([sys.executable, "-m", "flexrt", "hil", str(config),
                             "--duration", repr(duration), "--out", str(out), "--live", str(port)], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    text: list[str] = []
    threading.Thread(target=lambda: text.extend(proc.stdout or []), daemon=True).start()
    pids: dict[str, int] = {}
    samples: list[tuple[float, float, float, float]] = []  # (t since control start, ctl MB, recorder MB, file B)
    minute: list[tuple[float, float, float, float]] = []  # the sample of each whole minute
    start = None
    while proc.poll() is None:
        time.sleep(1.0)
        joined = "".join(text)
        m = re.search(r"controller started \(pid (\d+)\)", joined)
        if m and "controller" not in pids:
            pids["controller"] = int(m.group(1))
            start = time.monotonic()
            rec = subprocess.run(["pgrep", "-f", f"flexrt.app.bench.recording {out}"], capture_output=True,
                                 text=True).stdout.split()
            pids["recorder"] = int(rec[0]) if rec else -1
        if start is None:
            continue
        t = time.monotonic() - start
        mcap = out / "run.mcap"
        samples.append((t, _vmrss(pids["controller"]), _vmrss(pids["recorder"]),
                        mcap.stat().st_size if mcap.exists() else float("nan")))
        if int(t) % 60 == 0 and len(samples) > 1:
            minute.append(samples[-1])
            print(f"t {t:5.0f} s: controller {samples[-1][1]:.1f} MB, recorder {samples[-1][2]:.1f} MB, "
                  f"run.mcap {samples[-1][3] / 1e6:.1f} MB", flush=True)
    client.wait(60)
    # while the loop ran: the stop sequence frees memory and ends the processes (the samples after it are no soak)
    a = np.array([s for s in samples if np.isfinite(s[1]) and np.isfinite(s[3]) and s[0] <= duration])
    minute = [m for m in minute if np.isfinite(m[1]) and m[0] <= duration]
    if len(a) < 20:
        print("bench_live: the soak bench ended before 20 s of samples:\n" + "".join(text)[-2000:])
        return 1
    base = min(60.0, 0.25 * a[-1, 0])  # the RSS after the first minute (a shorter bench: its first quarter)
    after = a[a[:, 0] >= base]
    slope, icpt = np.polyfit(a[:, 0], a[:, 3], 1)
    dev = np.max(np.abs(a[:, 3] - (slope * a[:, 0] + icpt)))
    end = "".join(text).strip().splitlines()[-1] if proc.returncode else "completed"
    summary = (f"soak {duration:g} s with --live and a client (exit {proc.returncode}): controller RSS "
               f"{after[0, 1]:.1f} MB at {after[0, 0]:.0f} s -> {after[-1, 1]:.1f} MB at {after[-1, 0]:.0f} s "
               f"({after[-1, 1] - after[0, 1]:+.1f} MB), recorder {after[0, 2]:.1f} -> {after[-1, 2]:.1f} MB; "
               f"run.mcap grows {slope / 1e3:.0f} kB/s, at most {dev / 1e3:.0f} kB off a straight line ({end})")
    print(summary)
    lines += ["| t [s] | controller RSS [MB] | recorder RSS [MB] | run.mcap [MB] |", "|---|---|---|---|"]
    shown = minute if minute and minute[-1][0] == a[-1, 0] else [*minute, tuple(a[-1])]
    lines += [f"| {t:.0f} | {c:.1f} | {r:.1f} | {b / 1e6:.1f} |" for t, c, r, b in shown]
    lines += ["", summary + "."]
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--dir", type=Path, default=ROOT / "runs" / "bench-live")
    p.add_argument("--soak", type=float, default=None, metavar="S", help="one long live bench instead")
    p.add_argument("--config", type=Path, default=CONFIG, help="the benches' config (default: config/default.yaml)")
    p.add_argument("--page", type=Path, help="write the tables into this results page's 'live' block ('live-soak' "
                   "with --soak)")
    argv = sys.argv[1:]
    args = p.parse_args(argv)
    name = "live" if args.soak is None else "live-soak"
    if shutil.which("node") is None or not NODE_MODULES.is_dir():
        print("bench_live: node and the Foxglove client are needed: run scripts/install-test-deps", file=sys.stderr)
        return 2
    if args.page is not None and not preflight(args.page, name, "bench_live"):
        return 2
    start, lines = load_average(), []
    config = args.config.resolve()
    code = soak(args.dir / "soak", args.soak, lines, config) if args.soak is not None else pairs(args, lines)
    if code == 0 and args.page is not None:
        text = block("\n".join(lines), command_line("benchmarks/bench_live.py", argv), machine((start,
                                                                                               load_average())))
        if not publish(args.page, name, text, "bench_live"):
            return 2
    return code


def pairs(args: argparse.Namespace, lines: list[str]) -> int:
    """``--pairs`` interleaved benches each way; appends the per-bench table and the summary lines to ``lines``."""
    lines += ["| bench | exit | missed | sample-to-command p99 [us] | client's share of the decimated rows | stop |",
              "|---|---|---|---|---|---|"]
    rows = []
    for i in range(args.pairs):
        for live in (False, True):
            row = bench(args.dir / f"{i}-{'live' if live else 'plain'}", args.duration, live, args.config.resolve())
            rows.append(row)
            share = f", client got {100 * row['share']:.1f} % of the decimated rows" if row.get("share") else ""
            print(f"{'live ' if live else 'plain'} #{i}: exit {row['code']}, missed {row['missed']}, "
                  f"sample-to-command p99 {row['p99']} us{share}", flush=True)
            got = f"{100 * row['share']:.1f} %" if row.get("share") else ""
            lines.append(f"| {'--live + client' if live else 'plain'} #{i} | {row['code']} | {row['missed']} | "
                         f"{row['p99']} | {got} | {row['stop']} |")
    lines.append("")
    for live in (False, True):
        sel = [r for r in rows if r["live"] == live and r["p99"] is not None]
        missed, p99 = [r["missed"] for r in sel], [r["p99"] for r in sel]
        if sel:
            said = (f"{'with --live + client' if live else 'without --live'}: missed {min(missed)}-{max(missed)} "
                    f"(mean {statistics.mean(missed):.1f}), p99 {min(p99):.0f}-{max(p99):.0f} us "
                    f"(mean {statistics.mean(p99):.0f})")
            print(said)
            lines.append(f"- {said}")
    shares = [r["share"] for r in rows if r.get("share") is not None]
    if shares:
        said = f"client received {100 * min(shares):.1f}-{100 * max(shares):.1f} % of the decimated /records rows"
        print(said)
        lines.append(f"- {said}")
    said = mcap_figures(args.dir / "0-plain" / "run.mcap", args.duration)
    print(said)
    lines.append(f"- {said}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
