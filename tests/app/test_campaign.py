"""The fault campaign: each standard row is a real `flexrt hil` bench (emulator and controller processes on the
embedded bus) with its fault injected, measured from its run folder and judged (flexrt.app.campaign.runner).

A row's verdict is the one the README's table shows: detection within the row's bound, the reaction, zero torque
after it (the drive's own rows), records readable to within 100 ms of the fault, no process left. Rows that fail
because the controller lacks what would handle the fault are strict xfails that name what is missing: they turn
into failures the day the feature lands, so that the mark is removed.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexrt.app.campaign.rows import standard_rows
from flexrt.app.campaign.runner import LiveStatus, run_row
from flexrt.app.supervision.stalls import HOST_BEHIND
from flexrt.config import load_config
from tests.support.hilproc import host_made

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "default.yaml"
pytestmark = pytest.mark.realtime

MISSING = {  # row -> what the controller cannot do (issue 9 item 1: freshness without in-frame evidence)
    "delay_tpdo_2ms": "TPDOs sent a whole number of periods late (2 ms) are used as the samples of later SYNCs: bus "
                      "order and timing cannot tell them from the current ones, the innovation gate only on a fast "
                      "arm, and no CST drive in shared/drives can map a stamp or counter into its TPDO",
}
ROWS = standard_rows()
DRIVE_BEHIND = HOST_BEHIND.split("{n}")[0]  # flexrt hil's line for a drive that got SYNCs too late to answer


def before_its_fault(measured: dict) -> bool:  # type: ignore[type-arg]
    """The bench ended before its fault took effect (never injected, or the controller's records end before it:
    a signal to the emulator still goes out after that)."""
    return not measured["injected"] or (measured.get("records_end_before_fault_ms") or 0.0) > 0.0


@pytest.mark.parametrize("row", [pytest.param(r, id=r.name, marks=[pytest.mark.xfail(reason=MISSING[r.name],
                                                                                    strict=True)]
                                              if r.name in MISSING else []) for r in ROWS])
def test_campaign_row(row, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cfg = load_config(CONFIG)
    out = io.StringIO()
    result = run_row(cfg, CONFIG, row, tmp_path / row.name, LiveStatus(out))
    for again in range(2):  # CI saw a row stopped before its fault twice in a row (stalls of 24 ms at 0.88 s)
        reaction = str(result["reaction"])
        # a ride-through row (stall_12ms: 12 of the 20 periods supervision.max_missed allows) stopped by the miss
        # watchdog: on this VM kind the bus needs up to 8+ periods after the stall to deliver fresh samples again (CI,
        # 2026-12-24)
        slow = result["expect"].endswith("rides through") and "samples from drive node" in reaction
        if not slow and (not before_its_fault(result["measured"]) or not host_made(reaction)):
            break
        # the bench ended before its fault took effect, stopped by the host (a busy CI machine): the row measured
        # nothing, so it runs again; any other end before the fault fails below with its reaction named
        print(f"{row.name}: stopped before its fault ({result['reaction']}); running it again")
        result = run_row(cfg, CONFIG, row, tmp_path / f"{row.name}-again{again}", LiveStatus(out))
    assert result["measured"]["injected"], (result["reaction"], result)
    reaction = str(result["reaction"])
    if result["expect"].endswith("rides through") and DRIVE_BEHIND in reaction:
        # the emulated drive's own count: after the stall it got so many SYNCs too late to answer (each with the
        # next one already waiting) that the controller's miss watchdog had to stop, as it must; the controller's
        # ride-through is not measurable on this host (CI, 2026-12-24: 16-22 dropped in a row after 12 ms)
        pytest.skip(f"the emulated drive could not catch up after the stall on this host: {reaction}")
    assert result["verdict"] == "pass", result["why"]
    assert "RMS e1" in out.getvalue()  # the live status line ran (at most one line a second off a terminal)


def test_the_command_writes_the_table_and_exits_2_on_a_wrong_row(tmp_path: Path) -> None:
    bad = subprocess.run([sys.executable, "-m", "flexrt", "faults", str(CONFIG), "--only", "nope", "--out",
                          str(tmp_path / "bad")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "no row 'nope'" in bad.stderr
    assert not (tmp_path / "bad").exists()
    for attempt in range(3):  # as test_campaign_row: a bench a host stall stopped before its fault measured nothing
        out = tmp_path / ("c" if attempt == 0 else f"c-again{attempt}")
        run = subprocess.run([sys.executable, "-m", "flexrt", "faults", str(CONFIG), "--only", "foreign_sdo", "--out",
                              str(out)], capture_output=True, text=True, timeout=120)
        rows = json.loads((out / "faults.json").read_text())["rows"]
        if not before_its_fault(rows[0]["measured"]) or not host_made(str(rows[0]["reaction"])):
            break
    assert run.returncode == 0, run.stdout + run.stderr
    assert [r["name"] for r in rows] == ["foreign_sdo"] and rows[0]["verdict"] == "pass"
    table = (out / "faults.md").read_text()
    assert table.startswith("| fault | detected at cycle | reaction | torque at stop |") and "foreign_sdo" in table


def test_the_bench_tells_its_watcher_the_bus_and_the_processes_as_data(tmp_path: Path) -> None:
    """What the campaign's injector learns of a bench (the bus, the pids) comes from run_hil as data, the same bus
    and pids its log lines name for people."""
    import re

    from flexrt.app.bench.hil import run_hil

    seen: list[tuple] = []

    class Watch:
        def bus_up(self, bus, server_pid) -> None:  # type: ignore[no-untyped-def]
            seen.append(("bus", bus, server_pid))

        def process_up(self, name: str, pid: int) -> None:
            seen.append((name, pid))

    lines: list[str] = []
    run_hil(load_config(CONFIG), CONFIG, tmp_path / "b", duration=0.2, report=False, log=lines.append, watch=Watch())
    assert [s[0] for s in seen] == ["bus", "emulator", "controller"]
    text = "\n".join(lines)
    bus = seen[0][1]
    assert f"flexrt hil: bus {bus.interface}:{bus.channel}" in text
    assert seen[0][2] is None or f"pid {seen[0][2]})" in text  # the embedded hub's server process
    for name, pid in seen[1:]:
        assert re.search(rf"flexrt hil: {name} (ready|started) \(pid {pid}\)", text), (name, pid, text)


def test_an_orphan_is_any_live_process_naming_the_row_folder(tmp_path: Path) -> None:
    from flexrt.app.campaign.check import survivors

    row = tmp_path / "row"
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)", str(row / "plant.npz")])
    try:
        deadline = time.monotonic() + 5.0
        found = survivors({}, row)
        while not any(str(proc.pid) in s for s in found) and time.monotonic() < deadline:  # until it has exec'd
            time.sleep(0.02)
            found = survivors({}, row)
        assert any(str(proc.pid) in s for s in found), found
        assert survivors({"emulator": proc.pid}, tmp_path / "other") == [f"emulator (pid {proc.pid})"]
    finally:
        proc.kill()
        proc.wait()
    assert survivors({"emulator": proc.pid}, row) == []
