"""The live view with a third-party client: ``flexrt hil --live`` served to @foxglove/ws-protocol's client (node).

One bench with two clients of Foxglove's WebSocket protocol (the npm registry's ``@foxglove/ws-protocol`` over
``ws``, decoding with ``@foxglove/rosmsg2-serialization``; installed by ``scripts/install-test-deps`` into
``build/foxglove``): one stays to the end, the other drops its TCP connection mid-run without a close handshake.
While it runs a second ``--live`` bench on the same port is refused in one line. Then: the bench finished as usual,
every message the client decoded equals the record of its cycle (and the plant row of its SYNC), and the client got
at least 95 % of the decimated rows from its first one on.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexrt.master.records import ROW
from flexrt.recording import live, mcaprun
from tests.support.hilproc import CONFIG, ROOT, HilProcess

CLIENT = ROOT / "tests" / "support" / "foxglove" / "client.js"
NODE_MODULES = ROOT / "build" / "foxglove" / "node_modules"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1", NODE_PATH=str(NODE_MODULES))


def client(port: int, out: Path, *extra: str) -> subprocess.Popen:
    node = shutil.which("node")
    assert node is not None and NODE_MODULES.is_dir(), "node and the Foxglove client: run scripts/install-test-deps"
    return subprocess.Popen([node, str(CLIENT), f"ws://127.0.0.1:{port}", str(out), "--timeout", "150", *extra],
                            env=env(), stderr=subprocess.PIPE, text=True)


def received(path: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for line in path.read_text().splitlines():
        m = json.loads(line)
        out.setdefault(m["topic"], []).append(m)
    return out


def same(got: object, want: np.ndarray) -> bool:
    a = np.asarray(np.nan if got is None else got, dtype=float)
    a = np.where(np.equal(a, None), np.nan, a) if a.dtype == object else a
    return bool(np.array_equal(np.asarray(a, float), np.asarray(want, float), equal_nan=True))


@pytest.mark.realtime
def test_a_foxglove_client_watches_a_bench_and_gets_the_records(tmp_path: Path) -> None:
    port = free_port()
    stays, vanishes = client(port, tmp_path / "stays.jsonl"), client(port, tmp_path / "vanishes.jsonl",
                                                                     "--vanish-after", "0.5")
    bench = HilProcess(tmp_path / "run", 6.0, "--live", str(port))  # long enough for a second bench meanwhile
    try:
        assert bench.wait_line("controller started"), bench.text + bench.err
        second = subprocess.run([sys.executable, "-m", "flexrt", "hil", str(CONFIG), "--duration", "1", "--live",
                                 str(port), "--out", str(tmp_path / "second")], cwd=ROOT, env=env(),
                                capture_output=True, text=True, timeout=120)
        code = bench.finish()
    finally:
        for p in (bench.proc, stays, vanishes):
            if p.poll() is None:
                p.kill()
    text = bench.text + bench.err
    # the second live bench on the port: one line, exit 2, nothing run
    assert second.returncode == 2 and second.stdout == "" and "Traceback" not in second.stderr, second
    assert len(second.stderr.strip().splitlines()) == 1 and f"127.0.0.1:{port} is taken" in second.stderr
    assert not (tmp_path / "second").exists()
    # the bench: finished, its recording whole, a vanished client nothing to it
    assert code == 0 and "Traceback" not in text, text
    assert stays.wait(30) == 0 and vanishes.wait(30) == 0, (stays.stderr.read(), vanishes.stderr.read())
    run = mcaprun.read_run(tmp_path / "run" / mcaprun.FILE)
    with np.load(tmp_path / "run" / "records.npz") as z:
        rec = {k: z[k] for k in z.files}
    with np.load(tmp_path / "run" / "plant.npz") as z:
        plant = {k: z[k] for k in z.files}
    assert run.finished and len(run.rows["/records"]) == len(rec["cycle"])
    got = received(tmp_path / "stays.jsonl")
    assert len(received(tmp_path / "vanishes.jsonl").get("/records", [])) > 0
    # every decoded value equals the record of its cycle
    by_cycle = {int(c): i for i, c in enumerate(rec["cycle"])}
    msgs = got["/records"]
    for m in msgs:
        i = by_cycle[m["message"]["cycle"]]
        for name in ROW.names:
            assert same(m["message"][name], rec[name][i]), (name, m["message"][name], rec[name][i])
    every = live.decimation(1e-3)
    cycles = [m["message"]["cycle"] for m in msgs]
    assert all(c % every == 0 for c in cycles) and cycles == sorted(cycles)
    wanted = [c for c in rec["cycle"] if c % every == 0 and c >= cycles[0]]
    assert len(set(cycles)) >= 0.95 * len(wanted), (len(set(cycles)), len(wanted))
    # and the plant's rows equal the drive's record of their SYNC
    by_sync = {int(s): i for i, s in enumerate(plant["sync"])}
    prows = got["/plant"]
    assert len(prows) > 0.95 * len([s for s in plant["sync"] if s % every == 0 and s >= prows[0]["message"]["sync"]])
    for m in prows:
        i = by_sync[m["message"]["sync"]]
        assert same(m["message"]["x"], plant["x"][i]) and same(m["message"]["tau"], plant["tau"][i])


def test_a_taken_live_port_is_one_line_before_anything_runs(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        for cmd in ("hil", "run"):
            r = subprocess.run([sys.executable, "-m", "flexrt", cmd, str(CONFIG), "--live", str(port), "--out",
                                str(tmp_path / cmd)], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=120)
            assert r.returncode == 2 and r.stdout == "" and "Traceback" not in r.stderr, r
            assert r.stderr.count("\n") == 1 and f"127.0.0.1:{port} is taken" in r.stderr, r.stderr
            assert not (tmp_path / cmd).exists()


@pytest.mark.realtime
def test_flexrt_replay_serves_a_recording_to_a_foxglove_client_at_its_speed(tmp_path: Path) -> None:
    rows = np.zeros(4000, ROW)  # 4 s of records at 1 kHz
    rows["cycle"] = np.arange(4000)
    rows["k"] = np.arange(4000) - 100
    rows["y"] = np.sin(np.arange(4000) * 1e-3)
    rows["sample_to_command_us"][::3] = np.nan
    writer = mcaprun.RunWriter(tmp_path / mcaprun.FILE, {"flexrt_commit": "x"}, None)
    from flexrt.master.records import DOCS

    writer.write(writer.channel("/records", ROW, DOCS, {"period": 1e-3}), rows,
                 1_800_000_000_000_000_000 + rows["cycle"].astype(np.int64) * 1_000_000)
    writer.close()
    port = free_port()
    c = client(port, tmp_path / "got.jsonl")
    start = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "flexrt", "replay", str(tmp_path), "--port", str(port), "--speed", "4",
                        "--wait", "2"], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=120)
    took = time.monotonic() - start
    assert r.returncode == 0 and "Traceback" not in r.stderr, r
    assert c.wait(30) == 0, c.stderr.read()
    msgs = received(tmp_path / "got.jsonl")["/records"]
    every = live.decimation(1e-3)
    assert [m["message"]["cycle"] for m in msgs] == list(range(0, 4000, every))
    for m in msgs:
        i = m["message"]["cycle"]
        assert same(m["message"]["y"], rows["y"][i]) and same(m["message"]["sample_to_command_us"],
                                                               rows["sample_to_command_us"][i])
        assert int(m["log_time"]) == 1_800_000_000_000_000_000 + i * 1_000_000
    assert took >= 2.0 + 4.0 / 4 - 0.1  # paced: the 4 s at 4 x real time took their second


@pytest.mark.parametrize("args, says", [
    (["{tmp}/nothing"], "no run.mcap"),
    (["{tmp}", "--speed", "0"], "--speed: 0 is not a positive factor"),
    (["{tmp}", "--port", "70000"], "port 70000 is not a TCP port"),
])
def test_replay_bad_input_is_one_line(tmp_path: Path, args: list[str], says: str) -> None:
    writer = mcaprun.RunWriter(tmp_path / mcaprun.FILE, {}, None)
    writer.close()
    r = subprocess.run([sys.executable, "-m", "flexrt", "replay", *(a.format(tmp=tmp_path) for a in args)], cwd=ROOT,
                       env=env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == "" and r.stderr.count("\n") == 1 and says in r.stderr, r
