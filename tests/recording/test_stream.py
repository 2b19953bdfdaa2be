"""The stream format: rows written are rows read, a torn last row is ignored, a killed writer leaves a readable file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexrt.recording.stream import MAGIC, StreamError, StreamWriter, fields_of, header_bytes, read_stream

ROW = np.dtype([("i", "<i8"), ("x", "<f8", (3,)), ("flag", "u1"), ("check", "<f8")])
ROOT = Path(__file__).resolve().parents[2]


def rows(start: int, n: int) -> np.ndarray:
    r = np.zeros(n, ROW)
    r["i"] = np.arange(start, start + n)
    r["x"] = r["i"][:, None] * np.array([1.0, -0.5, 0.25])
    r["flag"] = r["i"] % 256
    r["check"] = np.sqrt(r["i"])
    return r


def test_rows_written_in_slices_are_read_back_bit_for_bit(tmp_path: Path) -> None:
    path = tmp_path / "s.stream"
    data = rows(0, 1000)
    w = StreamWriter(path, ROW, "test", {"period": 0.001, "name": "ü"})
    for a, b in ((0, 1), (1, 1), (1, 400), (400, 1000)):  # an empty slice too
        w.write(data[a:b])
    w.close()
    s = read_stream(path)
    assert s.kind == "test" and s.meta == {"period": 0.001, "name": "ü"} and s.torn_bytes == 0
    assert s.rows.dtype == ROW and s.rows.tobytes() == data.tobytes()
    assert (len(header_bytes("test", ROW, {})) % 16) == 0  # rows start aligned


def test_a_torn_last_row_is_ignored(tmp_path: Path) -> None:
    """A writer killed inside a write leaves part of a row: the reader returns the whole rows before it."""
    path = tmp_path / "s.stream"
    with StreamWriter(path, ROW, "test", {}) as w:
        w.write(rows(0, 7))
    whole = path.read_bytes()
    torn = rows(7, 1).tobytes()[: ROW.itemsize // 2]
    path.write_bytes(whole + torn)
    s = read_stream(path)
    assert len(s.rows) == 7 and s.torn_bytes == len(torn)
    assert list(s.rows["i"]) == list(range(7))


def test_a_header_only_stream_has_no_rows(tmp_path: Path) -> None:
    path = tmp_path / "s.stream"
    StreamWriter(path, ROW, "test", {"a": 1}).close()
    s = read_stream(path)
    assert len(s.rows) == 0 and s.meta == {"a": 1}


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 not ours", MAGIC, MAGIC + b"\xff\xff\x00\x00{"])
def test_what_is_not_a_stream_is_one_line(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.stream"
    path.write_bytes(content)
    with pytest.raises(StreamError) as e:
        read_stream(path)
    assert "\n" not in str(e.value) and str(path) in str(e.value)


def test_a_cut_header_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "s.stream"
    path.write_bytes(header_bytes("test", ROW, {"long": "x" * 100})[:40])
    with pytest.raises(StreamError, match="header cut"):
        read_stream(path)


def test_only_packed_numeric_rows() -> None:
    with pytest.raises(ValueError, match="packed"):
        fields_of(np.dtype({"names": ["a", "b"], "formats": ["u1", "<f8"], "offsets": [0, 8]}))
    with pytest.raises(ValueError, match="plain numeric"):
        fields_of(np.dtype([("o", object)]))


WRITER = """
import sys, numpy as np
sys.path.insert(0, sys.argv[2])
from tests.recording.test_stream import ROW, rows
from flexrt.recording.stream import StreamWriter
w = StreamWriter(sys.argv[1], ROW, "test", {})
i = 0
print("writing", flush=True)
while True:
    w.write(rows(i, 257))  # not a multiple of the page size: writes end anywhere in a page
    i += 257
"""


def test_a_writer_killed_by_sigkill_leaves_every_row_it_wrote_readable(tmp_path: Path) -> None:
    """A real process appending rows as fast as it can, SIGKILLed: the file is the header plus consecutive,
    intact rows (each row's content is a function of its index), nothing else but possibly one torn row."""
    path = tmp_path / "k.stream"
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(ROOT)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == "writing"
        time.sleep(0.3)
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
    s = read_stream(path)
    n = len(s.rows)
    assert n > 1000
    assert s.rows.tobytes() == rows(0, n).tobytes()
