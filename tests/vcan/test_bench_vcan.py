"""The whole ``flexrt hil`` bench on real SocketCAN vcan0, watched by can-utils.

One bench run (module fixture): ``python -m flexrt hil config/default.yaml --clock sync --time-scale X`` with
``candump -L vcan0`` capturing alongside. Then: tracking equals the offline simulation; the capture decodes with the
project's codec into the samples and commands the run recorded; the bench's bus.log equals the capture and replays
with canplayer; sample-to-command is measured from the kernel's receive stamps.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.vcan.vcanlib import (
    CONFIG,
    ROOT,
    TIME_SCALE,
    Candump,
    Frame,
    child_env,
    link_frame,
    out_dir,
    read_log,
    skipped_control_periods,
    tool,
)

pytestmark = [pytest.mark.vcan, pytest.mark.usefixtures("need_vcan")]

DURATION = float(os.environ.get("FLEXRT_VCAN_BENCH_DURATION", "1.0"))  # [s] of control
NODE = 1
SYNC, RPDO1, NMT = 0x080, 0x200 + NODE, 0x000
LINK = link_frame()  # the sample's link-position TPDO (drive.pdo_layout of the config)
FLAG_MISSED, FLAG_LATE = 1, 64


@dataclass
class Bench:
    out: Path
    rc: int
    stdout: str
    wall_s: float
    capture: list[Frame]
    timing: dict[str, Any]
    metrics: dict[str, Any]
    rec: dict[str, np.ndarray]
    plant: dict[str, np.ndarray]


@pytest.fixture(scope="module")
def bench(need_vcan: None, tmp_path_factory: pytest.TempPathFactory) -> Bench:
    out = out_dir(tmp_path_factory, "bench")
    cmd = [sys.executable, "-m", "flexrt", "hil", str(CONFIG), "--duration", repr(DURATION), "--clock", "sync",
           "--time-scale", repr(TIME_SCALE), "--out", str(out / "run")]
    t0 = time.monotonic()
    with Candump(out / "candump.log") as dump:
        done = subprocess.run(cmd, cwd=ROOT, env=child_env(out), stdin=subprocess.DEVNULL, capture_output=True,
                              text=True, timeout=900)
    wall = time.monotonic() - t0
    (out / "hil.stdout").write_text(done.stdout + done.stderr)
    run = out / "run"
    assert done.returncode == 0, f"flexrt hil failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    with np.load(run / "records.npz") as r:
        rec = {k: r[k] for k in r.files}
    with np.load(run / "plant.npz") as p:
        plant = {k: p[k] for k in p.files}
    return Bench(out, done.returncode, done.stdout, wall, dump.frames(), json.loads((run / "timing.json").read_text()),
                 json.loads((run / "metrics.json").read_text()), rec, plant)


def _scaling() -> Any:
    from flexrt.config import load_config
    from flexrt.model.build import drive_scaling

    return drive_scaling(load_config(CONFIG))


def _windows(frames: list[Frame]) -> list[list[Frame]]:
    """The frames from each controller SYNC (0x080, DLC 0) up to the next one."""
    out: list[list[Frame]] = []
    for f in frames:
        if f.can_id == SYNC and not f.extended and not f.error and len(f.data) == 0:
            out.append([])
        elif out:
            out[-1].append(f)
    return out


def test_bench_end_to_end_tracks_like_the_offline_simulation(bench: Bench) -> None:
    t, cmp = bench.timing, bench.metrics["comparison"]
    print(f"bench wall {bench.wall_s:.0f} s; cycles {t['cycles']}, missed {t['missed']}, overruns {t['overruns']}, "
          f"late {t['late_frames']}; rms_e1 bench {cmp['rms_e1_bench']:.6g} offline {cmp['rms_e1_offline']:.6g} "
          f"rel {cmp.get('rms_e1_relative_difference')}, identical {cmp.get('identical')}")
    assert "socketcan:vcan0" in bench.stdout  # auto picked the real SocketCAN interface
    assert t["bus"].startswith("socketcan:vcan0")
    assert t["completed"] is True and t["end"] == "completed" and t["error"] is None
    n_ctl = round(DURATION * 1000)
    k = bench.rec["k"]
    # Every control period is a record row or a period skipped after an overrun, and counted as such. A skip
    # needs a stall of a whole slowed-down period (40 ms at time scale 40) in the VM, which a busy TCG host
    # does now and then: allowed, but rare.
    skipped = skipped_control_periods(bench.rec)
    assert k.max() == n_ctl - 1 and int((k >= 0).sum()) + skipped == n_ctl
    assert skipped <= t["skipped_periods"] and skipped <= 0.01 * n_ctl, (skipped, t["skipped_periods"])
    assert t["send_failures"] == 0 and t["bad_frames"] == 0
    assert t["missed"] <= 0.02 * n_ctl, t["missed"]  # slow motion keeps the VM up
    assert cmp["samples_compared"] >= n_ctl - skipped - 1
    assert np.isfinite(cmp["rms_e1_bench"]) and cmp["rms_e1_bench"] < 0.05
    assert abs(cmp["rms_e1_relative_difference"]) < 0.10, cmp
    if t["missed"] == 0 and t["skipped_periods"] == 0 and t["late_frames"] == 0:
        # the sync clock with no missed frame: the bench is the offline simulation, sample for sample
        assert cmp["identical"] is True, cmp
        assert cmp["rms_e1_relative_difference"] == 0.0


def test_candump_capture_decodes_to_the_recorded_samples(bench: Bench) -> None:
    """candump's link counts (the sample's TPDO) -> y of every control cycle; RPDO1 -> controlword and torque u;
    the link counts -> what the emulator recorded for the same SYNC."""
    sc = _scaling()
    wins = _windows(bench.capture)
    rec, plant = bench.rec, bench.plant
    n = len(rec["k"])
    assert len(wins) == n, (len(wins), n)  # one SYNC per record row, none lost by candump
    assert len(plant["sync"]) == n  # and the drive saw each one
    checked_y = checked_u = plant_mismatch = 0
    for j in np.nonzero(rec["k"] >= 0)[0]:
        w = wins[j]
        rpdos = [f for f in w if f.can_id == RPDO1 and len(f.data) == 4]
        assert rpdos, f"no RPDO1 after SYNC {j}"
        cw, raw = (int.from_bytes(rpdos[0].data[0:2], "little"),
                   int.from_bytes(rpdos[0].data[2:4], "little", signed=True))
        assert cw == rec["controlword"][j] == 0x0F
        assert raw == sc.torque_raw(float(rec["u"][j])), (j, raw, rec["u"][j])
        checked_u += 1
        if rec["flags"][j] & (FLAG_MISSED | FLAG_LATE):
            continue
        before = w[: w.index(rpdos[0])]
        t3 = [f for f in before if LINK.matches(f)]
        assert t3, f"cycle {j}: a sample was used but no link-position TPDO precedes the RPDO1"
        counts = LINK.counts(t3[-1])
        assert sc.link_rad(counts) == rec["y"][j], (j, counts, rec["y"][j])
        plant_mismatch += counts != plant["link_counts"][j]
        checked_y += 1
    n_ctl = round(DURATION * 1000) - skipped_control_periods(rec)  # control cycles that ran (and sent SYNC)
    # a drive lagging a whole period behind (a VM stall) answers SYNC j-1 after SYNC j: without a SYNC counter the
    # controller cannot tell, and takes that sample as j's. Only next to missed / late cycles.
    t = bench.timing
    assert plant_mismatch <= 3 * (t["missed"] + t["late_frames"]), (plant_mismatch, t["missed"], t["late_frames"])
    assert checked_u == n_ctl and checked_y >= 0.98 * n_ctl, (checked_u, checked_y)


def test_bus_log_is_the_candump_capture(bench: Bench) -> None:
    """The bench's own bus.log (python-can can.Logger) parses as candump -L and holds exactly the frames candump
    captured, with the same kernel timestamps."""
    logged = read_log(bench.out / "run" / "bus.log")
    cap = bench.capture
    assert len(logged) > 3 * round(DURATION * 1000)  # SYNC, the sample TPDO(s) and RPDO1 in every cycle
    # in kernel-stamp order, as the capture is (Candump.frames: per-socket read order is not the bus's)
    logged = sorted(logged, key=lambda f: f.ts)
    assert [f.key for f in logged] == [f.key for f in cap]
    dts = [abs(a.ts - b.ts) for a, b in zip(logged, cap, strict=True)]
    assert max(dts) <= 2e-6, max(dts)  # the same skb stamp, formatted by two programs


def test_bus_log_replays_with_canplayer(bench: Bench) -> None:
    """A slice of bus.log (the lines as written, control phase) replayed by canplayer onto vcan0 arrives as is."""
    lines = [ln for ln in (bench.out / "run" / "bus.log").read_text().splitlines() if ln.strip()]
    first_rpdo = next(i for i, ln in enumerate(lines) if f" {RPDO1:03X}#0F00" in ln)
    part = lines[first_rpdo: first_rpdo + 600]
    src = bench.out / "replay-source.log"
    src.write_text("\n".join(part) + "\n")
    want = [f.key for f in read_log(src)]
    with Candump(bench.out / "replay-capture.log") as dump:
        # with the log's own timing (-t would send the slice in one burst, beyond candump's socket buffer)
        done = subprocess.run([tool("canplayer"), "-I", str(src)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    got = [f.key for f in dump.frames()]
    assert got == want, (len(got), len(want))
    assert {SYNC, LINK.cob_id, RPDO1} <= {k[0] for k in got}
    ts = [f.ts for f in dump.frames()]
    span_log, span_replay = part_span(src), ts[-1] - ts[0]
    assert 0.8 * span_log <= span_replay <= 1.5 * span_log + 1.0, (span_log, span_replay)  # timestamps were used


def part_span(path: Path) -> float:
    fr = read_log(path)
    return fr[-1].ts - fr[0].ts


def test_sample_to_command_is_measured_from_kernel_receive_stamps(bench: Bench) -> None:
    """records.sample_to_command_us starts at the sample's last TPDO's kernel receive stamp: it matches the bus's
    own RPDO1 stamp minus that TPDO's stamp (candump sees the same skb stamps), not the later user-space
    dequeue."""
    wins = _windows(bench.capture)
    rec = bench.rec
    diffs = []
    for j in np.nonzero((rec["k"] >= 0) & ((rec["flags"] & (FLAG_MISSED | FLAG_LATE)) == 0))[0]:
        w = wins[j]
        rpdo = next(f for f in w if f.can_id == RPDO1 and len(f.data) == 4)
        t3 = [f for f in w[: w.index(rpdo)] if LINK.matches(f)]
        bus_us = (rpdo.ts - t3[-1].ts) * 1e6
        diffs.append(float(rec["sample_to_command_us"][j]) - bus_us)
    diffs.sort()
    med, p05 = statistics.median(diffs), diffs[len(diffs) // 20]
    print(f"records - bus (us): p05 {p05:.0f}, median {med:.0f}, p95 {diffs[-len(diffs) // 20]:.0f}")
    # The RPDO1's stamp is taken inside send(); the record's end is just after it returns. A dequeue-based start
    # makes the record ~1 ms *shorter* than the bus interval in the VM.
    assert -100.0 <= med <= 600.0, med
    assert p05 >= -150.0, p05
