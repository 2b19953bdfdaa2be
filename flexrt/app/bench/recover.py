"""A run folder's finished forms rebuilt from the flight recorder's streams, after a process died without them.

The controller streams its records to ``records.stream`` and the emulator its rows to ``plant.stream`` as the run
goes (:mod:`flexrt.recording.stream`); at a normal end each process also writes the finished ``records.npz`` /
``plant.npz``. A process killed (SIGKILL, a crash) leaves only its stream. :func:`recover_run_folder` writes each
missing ``.npz`` from its stream, with the same arrays as the finished form (a torn last row ignored, so up to the
last flush: at most ~50-100 ms before the process died), and, where the controller wrote neither ``records.npz``
nor ``timing.json``, a ``timing.json`` of what the records hold, marked ``"recovered"``. It returns one line per
file it recovered, for the caller to print.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.master.records import FLAG_STOPPING, records_from_stream, timing_summary
from flexrt.recording import plant
from flexrt.recording.stream import Stream, StreamError, read_stream

RECORDS, PLANT, TIMING = "records", "plant", "timing.json"


def recover_run_folder(out_dir: Path) -> list[str]:
    """Write each ``.npz`` missing beside its ``.stream`` in ``out_dir``; one line per recovery (or per stream that
    could not be read). Never raises for a bad stream; a folder without streams gives no lines."""
    lines: list[str] = []
    for name, rebuild in ((RECORDS, _records), (PLANT, _plant)):
        npz, stream_path = out_dir / f"{name}.npz", out_dir / f"{name}.stream"
        if npz.exists() or not stream_path.exists():
            continue
        try:
            stream = read_stream(stream_path)
            what = rebuild(stream, out_dir)
        except (StreamError, OSError, ValueError, KeyError) as e:
            lines.append(f"{npz.name} missing and {stream_path.name} unreadable: {e}")
            continue
        torn = f", a torn last row of {stream.torn_bytes} B ignored" if stream.torn_bytes else ""
        lines.append(f"{npz.name} missing (its process did not finish): recovered from {stream_path.name}, "
                     f"{len(stream.rows)} rows{what}{torn}")
    return lines


def _records(stream: Stream, out_dir: Path) -> str:
    period = float(stream.meta["period"])
    rec = records_from_stream(stream.rows, period)
    t = rec.nominal_time()
    span = f" to t = {t[-1]:.3f} s" if rec.n else ""
    stopped = bool(rec.n and rec.flags[rec.n - 1] & FLAG_STOPPING)
    end = (f"the controller process ended without its outputs; records recovered from records.stream{span}"
           f"{' (in its stop sequence)' if stopped else ''}")
    meta: dict[str, Any] = {**stream.meta, "recovered": "records.stream", "completed": False, "end": end,
                            "error": end, "diverged_at": None}
    timing_path = out_dir / TIMING
    also = ""
    if not timing_path.exists():
        timing_path.write_text(json.dumps({**meta, **timing_summary(rec)}, indent=2, default=str) + "\n")
        also = ", and timing.json from them"
    rec.save(out_dir / f"{RECORDS}.npz", meta)
    return span + also


def _plant(stream: Stream, out_dir: Path) -> str:
    rows = stream.rows
    data: dict[str, Any] = plant.npz_arrays(rows)
    for k, v in {**stream.meta, "recovered": "plant.stream"}.items():
        data[f"meta_{k}"] = np.asarray(v)
    with open(out_dir / f"{PLANT}.npz", "wb") as f:
        np.savez(f, **data)
    t = rows["t"][np.isfinite(rows["t"])]
    return f" to t = {t.max():.3f} s" if t.size else " (the brake never released)"
