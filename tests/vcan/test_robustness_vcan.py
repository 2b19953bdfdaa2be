"""Emulator + controller on vcan0 under hostile conditions: cangen floods, a full transmit queue, error frames.

Each run is the bench's two processes (``python -m emulator`` and ``python -m flexrt run``, sync clock, slow
motion) without the report. Whatever happens: no process crashes, the records are complete, and a stop is a safe
one (torque 0, then controlword 0x06, 0x00, NMT pre-operational) with a clear one-line reason.
"""

from __future__ import annotations

import contextlib
import re
import socket
import struct
import subprocess
import time
from dataclasses import dataclass

import numpy as np
import pytest

from tests.vcan.vcanlib import (
    CAN_ERR_FLAG,
    CHANNEL,
    CONFIG,
    Candump,
    Frame,
    MiniBench,
    cangen,
    capture_drops,
    link_frame,
    out_dir,
    run_mini_bench,
    skipped_control_periods,
    tool,
)

pytestmark = [pytest.mark.vcan, pytest.mark.usefixtures("need_vcan")]

NODE = 1
SYNC, RPDO1, NMT = 0x080, 0x200 + NODE, 0x000
LINK = link_frame()  # the sample's link-position TPDO (drive.pdo_layout of the config)
FLAG_MISSED, FLAG_OVERRUN, FLAG_BAD, FLAG_STOPPING, FLAG_SEND_FAILED, FLAG_LATE = 1, 2, 4, 16, 32, 64
SAFETY_STOP_EXIT = 4
# reasons a controller may legitimately stop for under random foreign traffic (random NMT / SYNC / RPDO / SDO
# frames: on the controller's own COB-IDs they are foreign traffic, a stop of its own)
CLEAR_REASONS = re.compile(
    r"^(completed|EMCY from drive node 1: code 0x[0-9A-F]{4} \(.+\), error register 0x[0-9A-F]{2}"
    r"|drive node 1 left NMT operational \(heartbeat: .+\)|drive node 1 left operation enabled: .+"
    r"|drive node 1 reports a fault .+|no samples from drive node 1 for \d+ periods( \(.+\))?"
    r"|host stall of \d+ ms at t=\d+\.\d\d s: .+"  # the flood loads the VM: a stall it names (CI, 2026-12-24)
    r"|no heartbeat from drive node 1 for .+|CAN error frame on the bus .+"
    r"|following error [+-]\d\.\d{3} rad at t = \d+\.\d{3} s, beyond supervision\.max_following_error .+"
    r"|foreign traffic: .+|torque actual [+-]\d\.\d{3} N m disagrees with the command .+"  # the flood on own IDs
    r"|no usable samples from drive node 1 for \d+ periods .+|link encoder frozen at .+)$")


@dataclass
class Run:
    bench: MiniBench
    capture: list[Frame]
    timing: dict
    rec: dict
    plant: dict


def _run(out, duration: float, during, errors: bool = False) -> Run:
    with Candump(out / "candump.log", errors=errors) as dump:
        bench = run_mini_bench(out, duration, during)
    assert bench.control_started, f"control never started:\n{bench.controller.text[-3000:]}"
    return Run(bench, dump.frames(), bench.timing(), bench.records(), bench.plant())


def _no_crash(run: Run, controller_codes: tuple[int, ...]) -> None:
    for p in (run.bench.emulator, run.bench.controller):
        assert "Traceback" not in p.text, f"{p.name} crashed:\n{p.text[-3000:]}"
    assert run.bench.codes["emulator"] == 0, run.bench.emulator.text[-2000:]
    assert run.bench.codes["controller"] in controller_codes, (run.bench.codes, run.bench.controller.text[-2000:])


def _records_complete(run: Run, n_control: int) -> None:
    rec, t = run.rec, run.timing
    n = len(rec["k"])
    assert n == t["cycles_total"] and n > 0
    skipped_control_periods(rec)  # every control period a row, or a period skipped (a VM stall) and counted
    assert rec["k"].max() < n_control
    assert list(np.diff(rec["cycle"]) >= 1) == [True] * (n - 1)
    stop_rows = (rec["flags"] & FLAG_STOPPING) != 0
    if str(t.get("end") or "").startswith("foreign traffic"):  # against an intruder: quick stop at once, then NMT
        assert stop_rows[-1], rec["flags"][-5:]
        assert rec["controlword"][-1] == 0x02, rec["controlword"][-5:]
    else:  # the stop sequence ran and was recorded: shutdown, disable voltage, NMT
        assert stop_rows[-3:].all(), rec["flags"][-5:]
        assert list(rec["controlword"][-3:]) == [0x06, 0x00, 0x00]
    assert rec["u"][-1] == 0.0
    ctl = rec["k"] >= 0
    assert np.isfinite(rec["u"][ctl]).all()  # every control row has its command, the interrupted one included


def _last_commands_safe(run: Run) -> None:
    """The controller's last frames: RPDO1 torque 0, SYNC, RPDO1 0x06, SYNC, RPDO1 0x00, SYNC, NMT pre-operational
    (each RPDO1 is synchronous: only a SYNC after it makes the drive apply it); the drive ends disabled, torque 0."""
    cap = run.capture
    i_nmt = max(i for i, f in enumerate(cap) if f.can_id == NMT and f.data == bytes([0x80, NODE]))
    rpdos = [i for i, f in enumerate(cap[:i_nmt]) if f.can_id == RPDO1 and len(f.data) == 4 and not f.extended]
    if str(run.timing.get("end") or "").startswith("foreign traffic"):  # against an intruder: quick stop with
        assert cap[rpdos[-1]].data == bytes([0x02, 0x00, 0x00, 0x00]), cap[rpdos[-1]]  # torque 0 at once, then NMT
        assert any(f.can_id == SYNC and len(f.data) == 0 for f in cap[rpdos[-1]:i_nmt]), "no SYNC after it"
        tau, sw = float(run.plant["tau"][-1]), int(run.plant["statusword"][-1])
        if tau != 0.0 or sw & 0x6F == 0x27:  # a flood that goes on after the stop can command the drive itself
            # (random RPDO1 and NMT start frames): no master prevents that; what was the controller's is above
            foreign = [f for f in cap[i_nmt + 1:] if f.can_id in (RPDO1, NMT)]
            assert foreign, f"the drive ended at {tau} N m (statusword {sw:#06x}) with no frame after the NMT"
            print(f"the intruder went on after the stop: {len(foreign)} RPDO1/NMT frames; drive at {tau} N m")
        return
    assert cap[rpdos[-1]].data == bytes([0x00, 0x00, 0x00, 0x00]), cap[rpdos[-1]]
    assert cap[rpdos[-2]].data == bytes([0x06, 0x00, 0x00, 0x00]), cap[rpdos[-2]]
    assert cap[rpdos[-3]].data[2:4] == bytes([0x00, 0x00]), cap[rpdos[-3]]  # torque 0 at once, then controlwords
    for a, b in ((rpdos[-3], rpdos[-2]), (rpdos[-2], rpdos[-1]), (rpdos[-1], i_nmt)):
        assert any(f.can_id == SYNC and len(f.data) == 0 for f in cap[a:b]), f"no SYNC after {cap[a]}"
    p = run.plant
    assert p["tau"][-1] == 0.0
    assert p["statusword"][-1] & 0x4F == 0x40, hex(p["statusword"][-1])  # switch on disabled (0x00 applied)


def _clear_end(run: Run) -> str:
    t = run.timing
    end = t["end"]
    assert end and "\n" not in end and len(end) < 200, end
    assert CLEAR_REASONS.match(end), end
    if end != "completed":
        assert t["error"] == end
        assert f"flexrt run: {end}" in run.bench.controller.lines  # the one line on stderr
    return end


# ------------------------------------------------------------------------------------------------ floods

FLOOD_RANDOM = 400  # frames, 1 per 4 ms: random 11-bit IDs, random DLC 0-8, random data
FLOOD_SAMPLE = 200  # the link-position TPDO's ID with DLC 2 (it is 4 or 8): towards the controller
FLOOD_RPDO1 = 50  # 0x201 with DLC 3 (RPDO1 is 4): towards the drive


@pytest.fixture(scope="module")
def flood_run(need_vcan: None, tmp_path_factory: pytest.TempPathFactory) -> Run:
    out = out_dir(tmp_path_factory, "flood")

    def during(bench: MiniBench) -> None:
        # deterministic first (the controller counts them and controls on), then random IDs (a random EMCY, NMT
        # or heartbeat frame may stop the run, safely), then the drive's RPDO1 with DLC 3 (EMCY 0x8210 -> stop)
        with cangen("-I", f"{LINK.cob_id:X}", "-L", "2", "-D", "r", "-n", str(FLOOD_SAMPLE), "-g", "5"):
            pass
        with cangen("-I", "r", "-L", "r", "-D", "r", "-n", str(FLOOD_RANDOM), "-g", "4"):
            pass
        time.sleep(0.5)
        with cangen("-I", f"{RPDO1:X}", "-L", "3", "-D", "r", "-n", str(FLOOD_RPDO1), "-g", "5"):
            pass

    for attempt in range(3):  # a flood run a host stall ended early measured too little (CI, 2026-12-24: 18 samples)
        run = _run(out if attempt == 0 else out_dir(tmp_path_factory, f"flood-again{attempt}"), 0.5, during)
        end = str(run.timing.get("end") or "")
        if not (end.startswith("host stall") or "no samples from drive" in end):
            break
    return run


def test_flood_no_crash_safe_end_complete_records(flood_run: Run) -> None:
    r = flood_run
    t = r.timing
    end = _clear_end(r)
    print(f"flood: end {end!r}; cycles {t['cycles']}, missed {t['missed']}, bad_frames {t['bad_frames']}, "
          f"late {t['late_frames']}; emulator malformed {int(r.plant['meta_malformed_rpdos'])}, "
          f"ignored {int(r.plant['meta_ignored_frames'])}, rpdos {int(r.plant['meta_rpdos'])}")
    _no_crash(r, (0, SAFETY_STOP_EXIT))
    _records_complete(r, 500)
    _last_commands_safe(r)
    sent = {f.can_id for f in r.capture}
    assert LINK.cob_id in sent and RPDO1 in sent and len(sent) > 100  # the floods were on the bus


def test_flood_malformed_frames_are_counted(flood_run: Run) -> None:
    r = flood_run
    wrong = sum(1 for f in r.capture if f.can_id == LINK.cob_id and not f.extended and len(f.data) != LINK.dlc)
    assert wrong >= FLOOD_SAMPLE
    assert r.timing["bad_frames"] > 0 and r.timing["counters"]["bad_frames"] == r.timing["bad_frames"]
    assert (r.rec["flags"] & FLAG_BAD).any()
    # the drive: foreign IDs ignored; wrong-length RPDO1 counted and answered with EMCY 0x8210 - if it was still
    # NMT operational then (a random frame may have stopped the run before; then RPDOs are not even decoded)
    assert int(r.plant["meta_ignored_frames"]) >= 100
    cap = r.capture
    # replay the drive's NMT state from the capture: RPDOs are decoded only while it is operational
    operational, expected, op_at_first_bad = False, 0, None
    changed: set[float] = set()  # stamps of the NMT frames that changed the replayed state
    for f in cap:
        if f.can_id == NMT and not f.extended and len(f.data) == 2 and f.data[1] in (0, NODE):
            before = operational
            operational = f.data[0] == 0x01 or (operational and f.data[0] not in (0x02, 0x80, 0x81, 0x82))
            if operational != before:
                changed.add(f.ts)
        elif f.can_id == RPDO1 and not f.extended and len(f.data) != 4:
            if op_at_first_bad is None and len(f.data) == 3:
                op_at_first_bad = operational
            expected += operational
    # what the capture cannot order or did not see: a malformed RPDO1 stamped in the same microsecond as a state
    # change (candump's order of the two is not the bus's), and the frames candump's socket dropped (candump -d)
    tied = sum(1 for f in cap if f.can_id == RPDO1 and not f.extended and len(f.data) != 4 and f.ts in changed)
    drops = capture_drops(r.bench.out / "candump.log")
    counted = int(r.plant["meta_malformed_rpdos"])
    assert abs(counted - expected) <= tied + drops, (counted, expected, tied, drops)
    if op_at_first_bad:  # the RPDO1 flood met a running drive (no random frame had stopped the run before)
        assert expected > 0
        first_bad = next(i for i, f in enumerate(cap) if f.can_id == RPDO1 and len(f.data) == 3)
        emcy = [f for f in cap[first_bad:] if f.can_id == 0x080 + NODE and len(f.data) == 8]
        assert any(f.data[:2] == bytes([0x10, 0x82]) for f in emcy)
        assert r.timing["end"].startswith("EMCY from drive node 1: code 0x8210")
    else:
        print(f"flood: the run had stopped before the RPDO1 flood ({r.timing['end']})")


def test_flood_drive_applies_only_well_formed_rpdos(flood_run: Run) -> None:
    """Per SYNC the drive applies the newest 4-byte RPDO1 before it; DLC-3 frames never reach the torque."""
    from flexrt.config import load_config
    from flexrt.model.build import drive_scaling

    sc = drive_scaling(load_config(CONFIG))
    syncs: list[int] = []  # index in the capture of every frame the drive takes as SYNC (DLC 0 or 1)
    r = flood_run.capture
    for i, f in enumerate(r):
        if f.can_id == SYNC and not f.extended and not f.remote and len(f.data) <= 1:
            syncs.append(i)
    p = flood_run.plant
    assert len(p["sync"]) == len(syncs), (len(p["sync"]), len(syncs))  # the drive lost no frame either
    enabled = ((p["statusword"] & 0x6F) == 0x27) & (p["nmt"] == 0x05)
    checked = 0
    last_raw: int | None = None
    j = 0
    for row, idx in enumerate(syncs):
        while j < idx:
            f = r[j]
            if f.can_id == RPDO1 and not f.extended and len(f.data) == 4:
                last_raw = int.from_bytes(f.data[2:4], "little", signed=True)
            j += 1
        if enabled[row] and last_raw is not None:
            lim = 1000
            want = sc.torque_si(max(-lim, min(lim, last_raw)))
            assert p["tau"][row] == want, (row, p["tau"][row], want)
            checked += 1
    assert checked >= 30, checked


def test_flood_controller_uses_only_well_formed_tpdos(flood_run: Run) -> None:
    from flexrt.config import load_config
    from flexrt.model.build import drive_scaling

    sc = drive_scaling(load_config(CONFIG))
    rec = flood_run.rec
    cap = flood_run.capture
    # (the row a watchdog interrupted has no sample: y NaN)
    good = (rec["k"] >= 0) & ((rec["flags"] & (FLAG_MISSED | FLAG_LATE)) == 0) & np.isfinite(rec["y"])
    wins: list[list[Frame]] = []
    for f in cap:
        if f.can_id == SYNC and not f.extended and len(f.data) == 0:
            wins.append([])
        elif wins:
            wins[-1].append(f)
    valid_y = {sc.link_rad(LINK.counts(f)) for f in cap if LINK.matches(f)}
    assert good.sum() >= 30
    assert ((rec["flags"][rec["k"] >= 0] & FLAG_BAD) != 0).sum() >= 5  # controlled on through the bad frames
    assert all(y in valid_y for y in rec["y"][good])
    if len(wins) == len(rec["k"]):  # no foreign DLC-0 SYNC-id frame: cycle-exact
        for jj in np.nonzero(good)[0]:
            w = wins[jj]
            first_rpdo = next(i for i, f in enumerate(w) if f.can_id == RPDO1 and len(f.data) == 4)
            t3 = [f for f in w[:first_rpdo] if LINK.matches(f)]
            assert sc.link_rad(LINK.counts(t3[-1])) == rec["y"][jj]


# ------------------------------------------------------------------------------------------------ ENOBUFS


@contextlib.contextmanager
def _slow_qdisc() -> object:
    """tbf on vcan0, far below the bench's own frame rate: the queue fills, sends fail with ENOBUFS."""
    tc = tool("tc")
    subprocess.run([tc, "qdisc", "del", "dev", CHANNEL, "root"], capture_output=True)
    done = subprocess.run([tc, "qdisc", "add", "dev", CHANNEL, "root", "tbf", "rate", "1kbit", "burst", "160",
                           "limit", "48"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    try:
        yield
    finally:
        subprocess.run([tc, "qdisc", "del", "dev", CHANNEL, "root"], capture_output=True)


def test_full_transmit_queue_is_counted_and_stops_safely(need_vcan: None,
                                                         tmp_path_factory: pytest.TempPathFactory) -> None:
    out = out_dir(tmp_path_factory, "enobufs")

    def during(bench: MiniBench) -> None:
        with _slow_qdisc():
            bench.controller.wait(60)
            time.sleep(3.0)  # the drive's SYNC watchdog (20 periods) fires while the queue is still full

    run = _run(out, 0.5, during)
    t = run.timing
    print(f"enobufs: end {t['end']!r}; send_failures {t['counters']['send_failures']}, overruns {t['overruns']}, "
          f"missed {t['missed']}; drive send errors {int(run.plant['meta_send_errors'])}, "
          f"watchdog events {int(run.plant['meta_watchdog_events'])}")
    _no_crash(run, (SAFETY_STOP_EXIT,))
    assert re.match(r"^CAN transmit failing \(\d+ in consecutive cycles\): .*No buffer space available", t["end"]), t
    assert f"flexrt run: {t['end']}" in run.bench.controller.lines
    assert t["counters"]["send_failures"] >= 3
    failed = (run.rec["flags"] & FLAG_SEND_FAILED) != 0
    assert failed.any() and ((run.rec["flags"][failed] & FLAG_OVERRUN) != 0).all()  # counted as overruns too
    assert t["overruns"] >= 1
    _records_complete(run, 500)
    assert len(run.rec["k"][run.rec["k"] >= 0]) < 500  # stopped early
    # the drive noticed the silence itself (SYNC/RPDO watchdog -> 0x6007 reaction); whether its own few frames
    # then also met the full queue depends on when the queue drained (printed above, not a property of the stop)
    assert int(run.plant["meta_watchdog_events"]) >= 1


# ------------------------------------------------------------------------------------------------ error frames


def _send_error_frame() -> None:
    """A controller-problem error frame (CAN_ERR_CRTL, RX warning), as a CAN controller driver reports it."""
    with socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
        s.bind((CHANNEL,))
        s.send(struct.pack("=IB3x8s", CAN_ERR_FLAG | 0x004, 8, bytes([0x00, 0x04, 0, 0, 0, 0, 0, 0])))


def test_error_frame_stops_the_controller_safely(need_vcan: None, tmp_path_factory: pytest.TempPathFactory) -> None:
    out = out_dir(tmp_path_factory, "error-frame")
    sent_at: list[float] = []

    def during(bench: MiniBench) -> None:
        sent_at.append(time.time())
        _send_error_frame()

    run = _run(out, 0.5, during, errors=True)
    t = run.timing
    print(f"error frame: end {t['end']!r}; control cycles {t['cycles']}")
    _no_crash(run, (SAFETY_STOP_EXIT,))
    errs = [f for f in run.capture if f.error]
    assert len(errs) == 1 and errs[0].can_id == 0x004, errs  # candump saw it as an error frame
    assert t["end"].startswith("CAN error frame on the bus"), t["end"]
    assert "error frame" in t["error"] and f"flexrt run: {t['end']}" in run.bench.controller.lines
    _records_complete(run, 500)
    assert len(run.rec["k"][run.rec["k"] >= 0]) < 500
    _last_commands_safe(run)
    # it stopped at once: SYNCs after the error frame = the stop sequence's 3 (+ the cycle in flight)
    after = [f for f in run.capture if f.can_id == SYNC and len(f.data) == 0 and f.ts > errs[0].ts]
    assert len(after) <= 5, len(after)
    assert int(run.plant["meta_ignored_frames"]) >= 1
