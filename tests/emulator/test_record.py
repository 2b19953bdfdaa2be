"""The emulated drive's flight recorder: SYNC rows as before, the drive's own reactions between SYNCs as event rows,
streamed to disk as the run goes, and plant.npz with both."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emulator.record import FLUSH_INTERVAL, stream_path
from emulator.syncclock import CATCH_UP_PERIODS
from flexrt.protocol import cia301, cia402
from flexrt.recording import plant
from flexrt.recording.stream import read_stream
from tests.support.config import make_config
from tests.support.drive import Bench

OE = cia402.CW_ENABLE_OPERATION
SLOPE = 10000  # 0x6087 [per-mille/s]: 10 N m/s on the 1 N m drive


def test_the_drives_watchdog_ramp_after_the_master_went_silent_is_recorded_and_streamed(tmp_path: Path) -> None:
    cfg = make_config(drive={"torque_slope_permille_s": SLOPE}, emulator={"sync_timeout_periods": 20})
    path = tmp_path / "plant.stream"
    with Bench(cfg, canopen_master=False) as b:
        b.drive.recorder.stream_to(path, {"period": b.drive.period})
        b.start()
        b.enable()
        for _ in range(30):
            b.master.cycle(OE, 300)
        died = b.clock()
        on_disk = []
        for _ in range(100):  # the master is gone: no SYNC, no RPDO; the drive's timers run (1 ms ticks)
            b.clock.advance(0.001)
            b.master.step()
            on_disk.append(read_stream(path).rows)
        rows = b.drive.recorder.all_rows()
        b.drive.save_record(tmp_path / "plant.npz")
    after = rows[rows["wall"] > died]
    before = rows[: len(rows) - len(after)]
    # boot-up and NMT start are events; while SYNCs came, SYNC rows only
    assert list(before["kind"][:2]) == [plant.KIND_EVENT] * 2 and (before["kind"][2:] == plant.KIND_SYNC).all()
    assert len(after) and (after["kind"] == plant.KIND_EVENT).all()
    states = plant.state_names(after["state"])
    # the SYNC watchdog fires after 20 periods: EMCY 0x8250 and quick stop, then the 0x6087 ramp to zero
    first = after[0]
    assert first["emcys"] == rows["emcys"][0] + 1 and first["error_code"] == cia301.EMCY_RPDO_TIMEOUT
    assert first["wall"] - died == pytest.approx(0.021, abs=0.0015)
    assert states[0] == cia402.DriveState.QUICK_STOP_ACTIVE.value
    tau = after["tau"]
    assert tau[0] == pytest.approx(0.3, abs=0.011) and tau[-1] == 0.0
    assert states[-1] == cia402.DriveState.SWITCH_ON_DISABLED.value
    assert (np.diff(tau) < 0).all()
    # the ramp, row by row: 0x6087 over the drive's catch-up steps (every CATCH_UP_PERIODS + 1 ticks without SYNC;
    # the first one also covers the ticks just before the watchdog fired)
    step = CATCH_UP_PERIODS * 0.001
    assert (-np.diff(tau) <= SLOPE / 1000.0 * (np.diff(after["wall"]) + step) + 1e-9).all()
    ramp = after["wall"][-1] - after["wall"][0]
    assert 0.3 / (SLOPE / 1000.0) - 2 * step <= ramp <= 0.3 / (SLOPE / 1000.0) + 2 * step
    assert len(after) >= 6  # 0.3 N m at 10 N m/s: ~30 ms of ramp, a row each catch-up step
    # the stream never more than FLUSH_INTERVAL behind, and complete once saved
    behind = [sum(rows["wall"] <= died + 0.001 * (j + 1)) - len(d) for j, d in enumerate(on_disk)]
    assert max(behind) <= FLUSH_INTERVAL / 0.001 + 1
    assert read_stream(path).rows.tobytes() == rows.tobytes()
    with np.load(tmp_path / "plant.npz") as z:
        assert z["drive_tau"].tobytes() == rows["tau"].tobytes()
        assert list(z["drive_kind"][-len(after):]) == [plant.KIND_EVENT] * len(after)
        assert len(z["tau"]) == (rows["kind"] == plant.KIND_SYNC).sum() == 33  # the per-SYNC arrays as before


def test_sync_arrays_are_as_before_and_the_npz_is_rebuilt_from_the_stream_alone(tmp_path: Path) -> None:
    with Bench(canopen_master=False) as b:
        b.drive.recorder.stream_to(tmp_path / "plant.stream", {"period": b.drive.period})
        b.start()
        b.enable(torque_raw=50)
        for _ in range(10):
            b.master.cycle(OE, 50)
        b.master.nmt(cia301.NMT_PRE_OPERATIONAL)  # torque off at once: an event row
        b.drive.save_record(tmp_path / "plant.npz")
        arrays = b.drive.recorder.arrays()
    layout = {"sync": "int64", "wall": "float64", "t": "float64", "x": "float64", "tau": "float64",
              "statusword": "uint16", "nmt": "uint8", "link_counts": "int32", "motor_counts": "int32",
              "motor_velocity": "int32"}
    assert {k: str(v.dtype) for k, v in arrays.items()} == layout and arrays["x"].shape == (13, 4)
    rebuilt = plant.npz_arrays(read_stream(tmp_path / "plant.stream").rows)
    with np.load(tmp_path / "plant.npz") as z:
        for k in layout:
            assert z[k].tobytes() == arrays[k].tobytes() == rebuilt[k].tobytes(), k
        for k in plant.TIMELINE_FIELDS:
            assert z[f"drive_{k}"].tobytes() == rebuilt[f"drive_{k}"].tobytes(), k
        assert list(z["drive_kind"][2:]).count(plant.KIND_EVENT) == 1 and z["drive_tau"][-1] == 0.0
        assert z["drive_nmt"][-1] == cia301.HB_PRE_OPERATIONAL and z["tau"][-1] == pytest.approx(0.05)


def test_stream_path_is_beside_the_record() -> None:
    assert stream_path("runs/x/plant.npz") == Path("runs/x/plant.stream")
