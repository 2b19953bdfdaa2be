"""The controller's flight recorder: records streamed by the loop as it runs, and rebuilt from the stream alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexrt.master.records import FLUSH_INTERVAL, ROW, CycleRecords, records_from_stream
from flexrt.recording.stream import read_stream
from tests.support.rig import Rig

# records.npz as it was before the flight recorder, plus the sample's offset and SYNC stamps (time-stamped samples):
# key -> (dtype, shape after the row count)
NPZ_LAYOUT = {"cycle": ("int64", ()), "k": ("int64", ()), "wake_lateness_us": ("float64", ()),
              "sample_to_command_us": ("float64", ()), "compute_us": ("float64", ()), "y": ("float64", ()),
              "u": ("float64", ()), "dhat": ("float64", ()), "q1": ("float64", ()), "dq1": ("float64", ()),
              "tau_actual": ("float64", ()), "sample_offset_us": ("float64", ()), "sync_before": ("float64", ()),
              "sync_after": ("float64", ()), "sync_echo": ("float64", ()), "xhat": ("float64", (4,)),
              "statusword": ("uint16", ()),
              "controlword": ("uint16", ()), "skipped": ("uint32", ()), "flags": ("uint8", ()), "t": ("float64", ())}


def fill(rec: CycleRecords, cycle: int, control_from: int = 3) -> None:
    """One cycle's row as the loop writes it (enabling for the first cycles, then control)."""
    k = cycle - control_from if cycle >= control_from else None
    i = rec.open_row(cycle, k, 2.5 + cycle, 0)
    rec.put_sample(i, 0x1237, 0.001 * cycle, -0.01 * cycle)
    if k is not None:
        if k == 0:
            rec.control_start_cycle = cycle
        rec.put_step(i, k, 0.1 * k, (k, 2.0 * k, 3.0 * k, 4.0 * k), -k)
        rec.compute_us[i] = 5.0
    rec.finish_row(i, 0x0F, 8 if k is None else 0, 0.0)


def npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_rows_reach_the_stream_every_flush_interval_and_rebuild_the_same_npz(tmp_path: Path) -> None:
    period = 0.001
    rec = CycleRecords(400, period)
    rec.stream_to(tmp_path / "records.stream", {"rate_hz": 1000.0})
    on_disk = []
    for c in range(250):
        fill(rec, c)
        rec.stream(100.0 + c * period)
        on_disk.append(len(read_stream(tmp_path / "records.stream").rows))
    # a flush at the first call, then one every FLUSH_INTERVAL: never more than that behind
    lag = [c + 1 - n for c, n in enumerate(on_disk)]
    assert max(lag) <= round(FLUSH_INTERVAL / period) and min(lag) == 0
    assert len(set(on_disk)) == 1 + int(249 * period / FLUSH_INTERVAL + 1e-9)
    rec.save(tmp_path / "records.npz", {"end": "completed"})  # closes the stream: every row in it
    s = read_stream(tmp_path / "records.stream")
    assert s.kind == "records" and s.meta["rate_hz"] == 1000.0 and s.meta["period"] == period
    assert s.rows.tobytes() == rec.rows[:250].tobytes()
    finished = npz(tmp_path / "records.npz")
    assert {k: (str(v.dtype), v.shape[1:]) for k, v in finished.items() if k != "meta"} == NPZ_LAYOUT
    assert all(len(v) == 250 for k, v in finished.items() if k != "meta")
    records_from_stream(s.rows, period).save(tmp_path / "again.npz", {"end": "completed"})
    again = npz(tmp_path / "again.npz")
    assert finished.keys() == again.keys()
    for k in finished:
        assert finished[k].tobytes() == again[k].tobytes(), k


def test_the_row_is_one_packed_record_that_every_field_views() -> None:
    rec = CycleRecords(10, 0.001)
    fill(rec, 0)
    fill(rec, 3)
    assert rec.rows.dtype == ROW and ROW.itemsize == 161
    assert rec.rows["k"][1] == 0 and rec.k.base is not None and np.shares_memory(rec.k, rec.rows)
    assert np.isnan(rec.rows["u"][2:]).all() and (rec.rows["k"][2:] == -1).all()


def test_the_loop_streams_its_records_as_it_runs(tmp_path: Path) -> None:
    """The real loop against the emulated drive (lockstep): at every SYNC the stream on disk holds the rows of all
    but at most the last FLUSH_INTERVAL of cycles, and it does not flush every cycle."""
    rig = Rig(duration=0.3)
    path = tmp_path / "records.stream"
    rig.loop.records.stream_to(path, {})
    seen: list[tuple[int, int]] = []  # (rows finished, rows on disk) at each SYNC

    def look(n: int) -> None:
        seen.append((rig.loop.records.n - 1, len(read_stream(path).rows)))

    rig.before.append(look)
    try:
        result = rig.loop.run(rig.timer)
    finally:
        rig.close()
    assert result.completed
    per = round(FLUSH_INTERVAL / rig.cfg.period)
    assert all(0 <= done - disk <= per for done, disk in seen), [d - k for d, k in seen]
    flushes = len({disk for _, disk in seen})
    assert abs(flushes - len(seen) / per) <= 2
    rig.loop.records.save(tmp_path / "records.npz", {})
    assert len(read_stream(path).rows) == rig.loop.records.n
