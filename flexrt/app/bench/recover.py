"""A run folder's finished forms rebuilt from its recording, after a process died without them.

The run's recording is ``run.mcap`` (:mod:`flexrt.recording.mcaprun`), written as the run goes by the recorder
process from the controller's ``records.stream`` and the emulator's ``plant.stream`` (:mod:`flexrt.recording.stream`);
at a normal end each process also writes the finished ``records.npz`` / ``plant.npz``. A process killed (SIGKILL, a
crash) leaves only its rows in the recording. :func:`recover_run_folder` writes each missing ``.npz`` from
``run.mcap`` (read with the ``mcap`` package, a file cut by a SIGKILL of the recorder too), or, where the file holds
no such rows (no recorder ran, or it died first), from the stream, with the same arrays as the finished form (up to
the last flush: at most ~50-100 ms before the process died), and, where the controller wrote neither
``records.npz`` nor ``timing.json``, a ``timing.json`` of what the records hold, marked ``"recovered"``. It returns
one line per file it recovered, for the caller to print.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.master.records import FLAG_STOPPING, records_from_stream, timing_summary
from flexrt.recording import mcaprun, plant
from flexrt.recording.stream import Stream, StreamError, read_stream

RECORDS, PLANT, TIMING = "records", "plant", "timing.json"


def recover_run_folder(out_dir: Path) -> list[str]:
    """Write each ``.npz`` missing in ``out_dir`` from ``run.mcap`` or its ``.stream``; one line per recovery (or per
    source that could not be read). Never raises for a bad file; a folder without recordings gives no lines."""
    lines: list[str] = []
    recording: mcaprun.RunFile | None = None
    for name, rebuild in ((RECORDS, _records), (PLANT, _plant)):
        npz, stream_path = out_dir / f"{name}.npz", out_dir / f"{name}.stream"
        mcap_path = out_dir / mcaprun.FILE
        if npz.exists() or not (stream_path.exists() or mcap_path.exists()):
            continue
        stream: Stream | None = None
        if mcap_path.exists():
            try:
                recording = recording or mcaprun.read_run(mcap_path)
                stream = _from_mcap(recording, name)
            except (OSError, ValueError, KeyError) as e:
                lines.append(f"{mcap_path.name} unreadable: {e}")
        if stream is None and stream_path.exists():
            try:
                stream = read_stream(stream_path)
            except (StreamError, OSError) as e:
                lines.append(f"{npz.name} missing and {stream_path.name} unreadable: {e}")
                continue
        if stream is None:
            continue
        try:
            what = rebuild(stream, out_dir)
        except (OSError, ValueError, KeyError) as e:
            lines.append(f"{npz.name} missing and {stream.path.name} unusable: {e}")
            continue
        torn = f", a torn last row of {stream.torn_bytes} B ignored" if stream.torn_bytes else ""
        cut = (f" (cut: {recording.torn})" if stream.path.suffix == ".mcap" and recording is not None
               and recording.torn else "")
        lines.append(f"{npz.name} missing (its process did not finish): recovered from {stream.path.name}{cut}, "
                     f"{len(stream.rows)} rows{what}{torn}")
    return lines


def _from_mcap(recording: mcaprun.RunFile, name: str) -> Stream | None:
    """The rows of ``records`` or ``plant`` in the recording, as its stream would give them (None: none there)."""
    path = recording.path
    if name == RECORDS:
        rows = recording.rows.get(mcaprun.TOPIC_RECORDS)
        if rows is None or not len(rows):
            return None
        return Stream(path, "records", recording.channel_meta.get(mcaprun.TOPIC_RECORDS, {}), rows, 0)
    parts = [recording.rows[t] for t in (mcaprun.TOPIC_PLANT, mcaprun.TOPIC_EVENTS) if t in recording.rows]
    if not parts or not sum(len(p) for p in parts):
        return None
    rows = np.concatenate(parts)
    rows = rows[np.argsort(rows["wall"], kind="stable")]  # SYNC and event rows back in the drive's order
    meta = recording.channel_meta.get(mcaprun.TOPIC_PLANT) or recording.channel_meta.get(mcaprun.TOPIC_EVENTS, {})
    return Stream(path, "plant", meta, rows, 0)


def _records(stream: Stream, out_dir: Path) -> str:
    period = float(stream.meta["period"])
    rec = records_from_stream(stream.rows, period)
    t = rec.nominal_time()
    span = f" to t = {t[-1]:.3f} s" if rec.n else ""
    stopped = bool(rec.n and rec.flags[rec.n - 1] & FLAG_STOPPING)
    end = (f"the controller process ended without its outputs; records recovered from {stream.path.name}{span}"
           f"{' (in its stop sequence)' if stopped else ''}")
    source = stream.path.name
    meta: dict[str, Any] = {**{k: v for k, v in stream.meta.items() if k != "docs"}, "recovered": source,
                            "completed": False, "end": end,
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
    for k, v in {**stream.meta, "recovered": stream.path.name}.items():
        data[f"meta_{k}"] = np.asarray(v)
    with open(out_dir / f"{PLANT}.npz", "wb") as f:
        np.savez(f, **data)
    t = rows["t"][np.isfinite(rows["t"])]
    return f" to t = {t.max():.3f} s" if t.size else " (the brake never released)"
