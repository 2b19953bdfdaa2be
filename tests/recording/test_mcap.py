"""run.mcap: CDR rows that ROS 2's decoder reads back exactly, schemas naming every field's unit, the recorder
following a run folder's files into a file the ``mcap`` package reads, whole or cut by a SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from flexrt.master.records import DOCS, ROW
from flexrt.recording import cdr, mcaprun, plant
from flexrt.recording.recorder import READY, RunRecorder
from flexrt.recording.stream import StreamWriter
from flexrt.recording.tail import FRAME, CandumpTail, parse_line

ROOT = Path(__file__).resolve().parents[2]


def some_records(n: int, start: int = 0) -> np.ndarray:
    rows = np.zeros(n, ROW)
    rng = np.random.default_rng(start)
    for name in ROW.names:
        rows[name] = rng.integers(0, 200, rows[name].shape) if rows[name].dtype.kind in "iu" else \
            rng.normal(size=rows[name].shape)
    rows["cycle"] = np.arange(start, start + n)
    rows["sample_to_command_us"][::7] = np.nan  # a cycle without a sample: NaN goes through as NaN
    rows["sync_before"] = 1000.0 + rows["cycle"] * 1e-3
    rows["sync_before"][3::11] = np.nan  # a cycle without a SYNC stamp
    return rows


def test_rows_read_back_by_ros2s_decoder_equal_the_rows(tmp_path: Path) -> None:
    rows = some_records(500)
    w = mcaprun.RunWriter(tmp_path / "run.mcap", {"flexrt_commit": "abc"}, "rate_hz: 1000\n")
    w.write(w.channel("/records", ROW, DOCS, {"period": 1e-3}), rows, np.arange(500, dtype=np.int64) * 1000)
    w.close()
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(s.name, c.topic, m) for s, c, _, m in reader.iter_decoded_messages()]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attached = {a.name: a.data for a in reader.iter_attachments()}
    assert {(n, t) for n, t, _ in decoded} == {("flexrt_msgs/msg/CycleRecord", "/records")}
    for name in ROW.names:
        got = np.array([getattr(m, name) for _, _, m in decoded])
        assert np.array_equal(got, rows[name], equal_nan=True), name
    assert meta == {"flexrt": {"flexrt_commit": "abc"}} and attached == {"config.yaml": b"rate_hz: 1000\n"}


@pytest.mark.parametrize("dtype, docs", [(ROW, DOCS), (plant.ROW, plant.DOCS)])
def test_every_field_of_a_schema_names_its_unit(dtype: np.dtype, docs: dict[str, str]) -> None:
    lines = cdr.schema(dtype, docs).splitlines()
    assert [line.split()[1] for line in lines] == list(dtype.names)
    assert all("  # [" in line for line in lines), [line for line in lines if "  # [" not in line]


def test_a_misaligned_row_is_laid_out_as_cdr_does() -> None:
    layout = cdr.aligned(plant.ROW)  # kind is a uint8, sync an int64 after it: 7 bytes of padding
    assert layout.fields["sync"][1] == 8 and layout.fields["wall"][1] == 16
    rows = np.zeros(3, plant.ROW)
    rows["sync"] = [1, 2, 3]
    rows["x"][:, 2] = [0.5, np.nan, -1.0]
    back = cdr.decode(cdr.encode(rows), plant.ROW)
    assert back.tobytes() == rows.tobytes()


def test_candump_lines_become_frames() -> None:
    assert parse_line(b"(1798124299.204076) vcan0 701#7F R")[:4] == (1798124299.204076, 0x701, 1, 0)
    f = parse_line(b"(1.5) can0 12345678#0102")
    assert f[1:4] == (0x12345678, 2, 1) and list(f[4]) == [1, 2, 0, 0, 0, 0, 0, 0]
    assert parse_line(b"(2.0) can0 080#R") is not None and parse_line(b"garbage") is None
    assert parse_line(b"(2.0) can0 123##1112233") is None  # CAN FD: not in the CanFrame channel


def test_the_recorder_follows_the_files_as_they_grow(tmp_path: Path) -> None:
    stream = StreamWriter(tmp_path / "records.stream", ROW, "records", {"period": 1e-3, "opened_monotonic": 0.0,
                                                                        "opened_unix": 1.0e9, "docs": DOCS})
    (tmp_path / "bus.log").write_bytes(b"(1000000000.5) vcan0 080# R\n(1000000000.6) vcan0 18")  # a torn last line
    rec = RunRecorder(tmp_path, tmp_path / "run.mcap", log=lambda s: None)
    rows = some_records(300)
    stream.write(rows[:120])
    assert rec.poll() == 121  # 120 rows and the one whole line
    with open(tmp_path / "bus.log", "ab") as f:
        f.write(b"1#1122334455667788 R\n")
    stream.write(rows[120:])
    assert rec.poll() == 181
    rec.close()
    run = mcaprun.read_run(tmp_path / "run.mcap")
    assert run.finished and run.torn is None
    assert run.rows["/records"].tobytes() == rows.tobytes()
    assert run.channel_meta["/records"]["period"] == 1e-3 and "docs" not in run.channel_meta["/records"]
    t = run.log_ns["/records"]
    assert (np.diff(t) > 0).all()  # a row without a SYNC stamp is put at its cycle's place
    ok = np.isfinite(rows["sync_before"])
    assert np.array_equal(t[ok], np.round((rows["sync_before"][ok] + 1.0e9) * 1e9).astype(np.int64))
    frames = run.rows["/can"]
    assert frames.dtype == FRAME and list(frames["arbitration_id"]) == [0x80, 0x181]
    assert list(frames["data"][1]) == [0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]


def test_candump_tail_keeps_a_torn_line_for_later(tmp_path: Path) -> None:
    (tmp_path / "bus.log").write_bytes(b"(1.0) vcan0 080#")
    tail = CandumpTail(tmp_path / "bus.log")
    assert len(tail.read()) == 0
    with open(tmp_path / "bus.log", "ab") as f:
        f.write(b"\n")
    assert len(tail.read()) == 1 and tail.bad_lines == 0


@pytest.mark.realtime
def test_a_recorder_killed_by_sigkill_leaves_a_file_read_to_within_100_ms(tmp_path: Path) -> None:
    """The recorder process on a run folder that a writer fills at 1 kHz; SIGKILLed mid-run: the mcap package's
    streaming reader reads the cut file, up to within 100 ms of the kill."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "flexrt.recording.recorder", str(tmp_path)], env=env,
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.strip() == READY:
                break
        stream = StreamWriter(tmp_path / "records.stream", ROW, "records",
                              {"period": 1e-3, "opened_monotonic": time.monotonic(), "opened_unix": time.time()})
        rows = some_records(1500)
        start = time.monotonic()
        for i in range(0, 1500, 50):  # the controller's flushes: 50 rows every 50 ms
            rows["sync_before"][i: i + 50] = time.monotonic()
            stream.write(rows[i: i + 50])
            time.sleep(max(0.0, start + (i + 50) * 1e-3 - time.monotonic()))
        killed = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    run = mcaprun.read_run(tmp_path / "run.mcap")  # mcap's StreamReader: no summary needed
    assert not run.finished
    got = run.rows["/records"]
    assert got.tobytes() == rows[: len(got)].tobytes()
    lost = rows["sync_before"][len(got):]  # handed to the kernel, not yet in the MCAP: of the last 100 ms only
    assert len(got) and (lost > killed - 0.1).all(), (len(got), killed - lost.min(initial=killed))


def test_the_shipped_foxglove_layout_plots_fields_the_channels_have() -> None:
    """config/foxglove/flexrt-layout.json: every message path is a field (and index) of its channel's rows."""
    import json
    import re

    from flexrt.app.bench.recording import TRACKING

    rows = {"/records": ROW, "/plant": plant.ROW, "/drive/events": plant.ROW, "/tracking": TRACKING}
    layout = json.loads((ROOT / "config" / "foxglove" / "flexrt-layout.json").read_text())
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in layout["configById"].values() if "topicPath" in c]
    assert len(paths) >= 20
    for path in paths:
        m = re.fullmatch(r"(/[a-z/]+?)(?:\.([a-z0-9_]+)(?:\[(\d)\])?)?", path)
        assert m is not None and m.group(1) in rows, path
        topic, name, index = m.groups()
        if name is not None:
            assert name in rows[topic].names, path
            shape = rows[topic].fields[name][0].shape
            assert (index is None) == (shape == ()) and (index is None or int(index) < shape[0]), path
    panels = set(re.findall(r"[A-Za-z]+![a-z0-9]+", json.dumps(layout["layout"])))
    assert panels == set(layout["configById"])  # every panel placed, none missing


@pytest.mark.realtime
def test_a_full_disk_stops_the_recording_in_one_line_and_the_recorder_goes_on(tmp_path: Path) -> None:
    """The recorder's file may not grow past 64 kB (RLIMIT_FSIZE, as a full disk): one line, it keeps running, and
    a stop still ends it with exit 0; what reached the file before stays readable."""
    import resource

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() fails with EFBIG instead of killing the process
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 << 10, 64 << 10))

    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    stream = StreamWriter(tmp_path / "records.stream", ROW, "records",
                          {"period": 1e-3, "opened_monotonic": time.monotonic(), "opened_unix": time.time()})
    proc = subprocess.Popen([sys.executable, "-m", "flexrt.recording.recorder", str(tmp_path)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=limit)
    try:
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.strip() == READY:
                break
        rows = some_records(3000)
        for i in range(0, 3000, 100):
            stream.write(rows[i: i + 100])
            time.sleep(0.02)
        time.sleep(0.3)
        assert proc.poll() is None  # still running
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = "".join(lines) + out
    assert proc.returncode == 0 and "Traceback" not in text, text
    stopped = [line for line in text.splitlines() if "recording stopped" in line]
    assert len(stopped) == 1 and "File too large" in stopped[0], text
    run = mcaprun.read_run(tmp_path / "run.mcap")
    got = run.rows.get("/records", np.zeros(0, ROW))
    assert 0 < len(got) < 3000 and got.tobytes() == rows[: len(got)].tobytes()


def test_a_simulation_writes_its_samples_to_run_mcap(tmp_path: Path) -> None:
    """``flexrt sim``'s run.mcap: a /sim/<controller> channel per controller, its samples equal to the trace."""

    from flexrt.commands.sim import _write_mcap
    from flexrt.config import load_config
    from flexrt.sim.closed_loop import TRACE_FIELDS, simulate

    cfg = load_config(ROOT / "config" / "default.yaml")
    name = next(iter(cfg.controllers))
    tr = simulate(cfg, name)
    _write_mcap(cfg, tmp_path, [tr])
    with open(tmp_path / "run.mcap", "rb") as f:
        decoded = [(c.topic, m) for _, c, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages()]
    assert {t for t, _ in decoded} == {f"/sim/{name}"} and len(decoded) == tr.n
    for field in TRACE_FIELDS:
        assert np.array_equal([getattr(m, field) for _, m in decoded], tr[field], equal_nan=True), field
