"""The live view's cost to the loop, and the run's MCAP: interleaved default benches with and without ``--live``.

    python benchmarks/bench_live.py [--pairs 3] [--duration 20] [--dir runs/bench-live]

Runs ``flexrt hil config/default.yaml --duration D`` ``--pairs`` times each way, alternating: plain, then with
``--live PORT`` and a subscribed third-party client (``tests/support/foxglove/client.js``: @foxglove/ws-protocol
under node, decoding every message; ``scripts/install-test-deps`` installs it). Prints per bench the missed
samples and the sample-to-command p99 (timing.json), and for the live benches the share of the decimated
``/records`` rows the client received from its first one on; then the spread of the plain benches against the
live ones. Last, for the first bench's ``run.mcap``: its size per second of run (zstd chunks) and the time to open
it with the ``mcap`` package (summary only, and every message decoded by ROS 2's CDR decoder).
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

from flexrt.recording.live import decimation  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


BUSY = "another bench is running"


def bench(out: Path, duration: float, live: bool, attempts: int = 60) -> dict:
    """One bench (waiting while someone else's holds the machine's bench claim)."""
    for _ in range(attempts):
        row = _bench(out, duration, live)
        if not row.pop("busy"):
            return row
        time.sleep(5.0)
    raise SystemExit(f"bench_live: the machine's bench claim stayed taken for {5 * attempts} s")


def _bench(out: Path, duration: float, live: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), NODE_PATH=str(NODE_MODULES), OPENBLAS_NUM_THREADS="1")
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "flexrt", "hil", str(ROOT / "config" / "default.yaml"), "--duration",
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
           "p99": (timing.get("sample_to_command_us") or {}).get("p99")}
    if live and r.returncode == 0:
        got = [json.loads(line)["message"]["cycle"] for line in out.with_suffix(".jsonl").read_text().splitlines()]
        with np.load(out / "records.npz") as z:
            cycles = z["cycle"]
        every = decimation(1e-3)
        wanted = int(((cycles % every == 0) & (cycles >= (got[0] if got else 0))).sum())
        row["share"] = len(set(got)) / wanted if wanted else None
    return row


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


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--dir", type=Path, default=ROOT / "runs" / "bench-live")
    args = p.parse_args()
    if shutil.which("node") is None or not NODE_MODULES.is_dir():
        print("bench_live: node and the Foxglove client are needed: run scripts/install-test-deps", file=sys.stderr)
        return 2
    rows = []
    for i in range(args.pairs):
        for live in (False, True):
            row = bench(args.dir / f"{i}-{'live' if live else 'plain'}", args.duration, live)
            rows.append(row)
            share = f", client got {100 * row['share']:.1f} % of the decimated rows" if row.get("share") else ""
            print(f"{'live ' if live else 'plain'} #{i}: exit {row['code']}, missed {row['missed']}, "
                  f"sample-to-command p99 {row['p99']} us{share}", flush=True)
    for live in (False, True):
        sel = [r for r in rows if r["live"] == live and r["p99"] is not None]
        missed, p99 = [r["missed"] for r in sel], [r["p99"] for r in sel]
        if sel:
            print(f"{'with --live + client' if live else 'without --live     '}: missed {min(missed)}-{max(missed)} "
                  f"(mean {statistics.mean(missed):.1f}), p99 {min(p99):.0f}-{max(p99):.0f} us "
                  f"(mean {statistics.mean(p99):.0f})")
    shares = [r["share"] for r in rows if r.get("share") is not None]
    if shares:
        print(f"client received {100 * min(shares):.1f}-{100 * max(shares):.1f} % of the decimated /records rows")
    print(mcap_figures(args.dir / "0-plain" / "run.mcap", args.duration))
    return 0


if __name__ == "__main__":
    sys.exit(main())
