"""Supervision of the bench, with real processes on the embedded bus (issue 9, item 4): an interruption reaches
torque 0 at once; SIGKILL of `flexrt hil` leaves no process and no PM QoS setting behind; a second bench refuses
while the first runs on; the hub's death ends the controller with the bus error's code, its records written; a
stop after a host stall names the stall."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from benchmarks.stoplatency import torque_zero_after
from emulator.__main__ import LATE_LINE
from flexrt.app.supervision.interrupts import Terminated, forwarding_interrupts, terminate_interrupts
from flexrt.app.supervision.stalls import BUS_FROZEN, bus_stall, controller_stall, explain_stop, stall_record
from flexrt.errors import BusError
from flexrt.master.records import FLAG_STOPPING
from flexrt.rt.process import CPU_RESUME_LATENCY
from tests.support.config import ROOT
from tests.support.hilproc import CONFIG, ENV, PIDS, HilProcess, in_control_after_stalls, pid_alive

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

NODE = 1  # drive.node_id of config/default.yaml
FIRST = 12.0  # [s] of control of the first bench: still running while two more commands start up (~3 s each in CI)


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc: children of children too)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
    out: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


@contextlib.contextmanager
def _fallback_handlers() -> Iterator[None]:
    """While inside, a signal the code under test does not handle is ignored here instead of ending pytest."""
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    before = {s: signal.signal(s, lambda *a: None) for s in sigs}
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def _nothing_in(folder: Path) -> bool:
    """No such folder, or an empty one (the command may create its output folder before the bench refuses)."""
    return not folder.exists() or not any(folder.iterdir())


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_are_interruptions(sig: signal.Signals) -> None:
    """A real signal to this process: inside terminate_interrupts it raises Terminated (a KeyboardInterrupt)."""
    with _fallback_handlers(), pytest.raises(Terminated, match=sig.name), terminate_interrupts():
        os.kill(os.getpid(), sig)
        time.sleep(2)  # the handler runs at the next bytecode; reached only if it is not there


def test_repeated_sigterms_do_not_cut_the_exit_path_short() -> None:
    """PR_SET_PDEATHSIG fires once per thread of a dying multi-threaded parent: the first SIGTERM interrupts, the
    repeats during the clean-up (here after the inner scope ended too, where the records are written) are absorbed,
    and once the outermost scope ends a SIGTERM interrupts again."""
    cleaned = False
    with _fallback_handlers():
        with pytest.raises(Terminated), terminate_interrupts():
            try:
                with terminate_interrupts():  # the command's scope around execute's
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(5)  # reached only if the handler did not raise
            finally:  # the clean-up and the files: more SIGTERMs come, none interrupts it
                for _ in range(3):
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(0.01)
                cleaned = True
        assert cleaned
        with pytest.raises(Terminated), terminate_interrupts():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)


def test_forwarding_passes_every_signal_on_and_interrupts_once() -> None:
    """The supervisor's handler forwards each signal at once and raises only for the first, so that the clean-up
    the first one started is not broken off by the next."""
    got: list[int] = []
    with _fallback_handlers(), pytest.raises(KeyboardInterrupt), forwarding_interrupts(got.append):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        finally:  # the clean-up: more signals come, none interrupts it
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.05)
    assert got == [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


def _records(n: int, stop_rows: int = 3) -> dict[str, np.ndarray]:
    """n control cycles at 1 kHz that woke 5 us late, then the stop sequence's rows."""
    total = n + stop_rows
    flags = np.zeros(total, np.uint8)
    flags[n:] = FLAG_STOPPING
    return {"cycle": np.arange(total), "skipped": np.zeros(total, np.uint32),
            "wake_lateness_us": np.full(total, 5.0), "flags": flags}


def test_a_stall_is_found_in_the_wake_ups_or_inside_the_stopping_cycle() -> None:
    """The controller's side of a host stall, on records as the loop writes them (1 kHz, cycle 0 due at 100 s):
    a late wake-up 10 ms before the stop; a freeze inside the cycle that stopped (no later wake-up shows it: only
    the time the stop took does); neither; and the bench's verdict against the emulator's own loop gaps."""
    period, first = 1e-3, 100.0
    rec = _records(1000)
    rec["skipped"][990], rec["wake_lateness_us"][990] = 59, 400.0  # woke 59.4 ms after its deadline
    s = controller_stall(rec, period, 1.0, 0, first, first + 1.004)
    assert s is not None and s.length == pytest.approx(0.0594) and s.t == pytest.approx(0.990 - 0.059)
    assert s.end == pytest.approx(first + 0.9904)
    rec = _records(1000)  # frozen 60 ms while cycle 999 waited for its sample; stopped on arrival, 3 stop rows
    s = controller_stall(rec, period, 1.0, 0, first, first + 0.999 + 0.001 + 0.060 + 0.003)
    assert s is not None and s.length == pytest.approx(0.060, abs=1e-4) and s.t == pytest.approx(1.000, abs=1e-4)
    assert controller_stall(_records(1000), period, 1.0, 0, first, first + 1.0035) is None
    timing = {"host_stall": {"t": s.t, "length": s.length, "start": s.start, "end": s.end, "reason": "EMCY ..."}}
    gap = f"flexrt-emulator: loop gap of 58.0 ms ending at {first + 1.059:.6f} s (monotonic)"
    assert explain_stop(timing, [gap], "x").startswith("host stall of 60 ms at t=1.00 s: both processes were frozen")
    assert "the controller was frozen" in explain_stop(timing, [], "x")
    only_drive = {"stop_monotonic": first + 1.02, "control_start_monotonic": first, "time_scale": 1.0}
    assert explain_stop(only_drive, [gap], "no samples from drive node 1 for 20 periods").startswith(
        "host stall of 58 ms at t=1.00 s: the emulator was frozen")
    assert explain_stop(only_drive, [gap], "following error +0.6 rad") == "following error +0.6 rad"
    late = "no samples from drive node 1 for 20 periods (19 of them ...: the drive answers late)"
    assert explain_stop(only_drive, [], late) == (  # no process frozen: on the bench, the emulator was too slow
        f"host too slow: the emulated drive's answers came after the deadline; see README 'Real-time' ({late})")
    assert explain_stop(only_drive, [gap], late).startswith("host stall of 58 ms at t=1.00 s: the emulator was frozen")
    plain = "no samples from drive node 1 for 20 periods"
    behind = LATE_LINE.format(n=25, end=first + 1.021)  # the emulator's own line (emulator/__main__.py)
    assert explain_stop(only_drive, [behind], plain) == (  # the drive dropped them: too late to answer
        f"host too slow: the emulated drive got 25 SYNCs in a row too late to answer them; see README 'Real-time' "
        f"({plain})")
    earlier = LATE_LINE.format(n=25, end=first + 0.5)
    assert explain_stop(only_drive, [earlier], plain) == plain  # a run that ended long before the stop: not it
    assert explain_stop(only_drive, [behind], "following error +0.6 rad") == "following error +0.6 rad"


def test_a_bus_stall_is_the_run_of_periods_whose_own_syncs_never_came_back() -> None:
    """The bus server's side of a host stall, from the records' SYNC echoes (1 kHz, control from cycle 100): the
    hub echoed every SYNC until cycle 1000, then none for the 21 periods before the stop sequence. A run that
    never saw an echo (a bus that does not echo), an echo in the last period, or a gap shorter than MIN_STALL is
    none; a stop with its bus stall keeps who was frozen for the bench's verdict."""
    rec = _records(1021)
    rec["sync_echo"] = np.arange(1024, dtype=float) * 1e-3
    rec["sync_echo"][1000:] = np.nan  # the stop sequence's rows have none either: they do not count
    s = bus_stall(rec, 1e-3, 1.0, 100)
    assert s is not None and s.length == pytest.approx(0.021) and s.t == pytest.approx(0.900)
    assert bus_stall(rec, 1e-3, 2.0, 100).length == pytest.approx(0.042)  # wall time at time_scale 2
    never = {**rec, "sync_echo": np.full(1024, np.nan)}
    assert bus_stall(never, 1e-3, 1.0, 100) is None
    last = {**rec, "sync_echo": rec["sync_echo"].copy()}
    last["sync_echo"][1020] = 1.02
    assert bus_stall(last, 1e-3, 1.0, 100) is None
    short = {**rec, "sync_echo": rec["sync_echo"].copy()}
    short["sync_echo"][:1017] = 0.5
    assert bus_stall(short, 1e-3, 1.0, 100) is None  # 4 periods: below MIN_STALL
    timing = {"host_stall": stall_record(s, "no samples from drive node 1 for 20 periods", BUS_FROZEN)}
    assert explain_stop(timing, [], "x") == (
        "host stall of 21 ms at t=0.90 s: the bus was frozen (none of the controller's own SYNCs came back, "
        "up to the stop); see README 'Real-time' (no samples from drive node 1 for 20 periods)")


def test_an_interruption_reaches_torque_zero_at_once(tmp_path: Path) -> None:
    """SIGINT (Ctrl-C), SIGTERM and SIGHUP to `flexrt hil` mid-run: the controller gets it from the signal handler,
    and the first RPDO1 with torque 0 follows within milliseconds (bound on the median: 100 ms; the benchmark
    measures ~1-2 ms). Torque stays 0 after it, the drive's applied torque ends at 0, and the bench ends as an
    interruption: exit 130, one line, no traceback."""
    delays = []
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        bench = in_control_after_stalls(tmp_path / sig.name)
        out = bench.out
        t_signal = time.time()
        bench.proc.send_signal(sig)
        code, text, err = bench.finish(), bench.text, bench.err
        assert code == 130, (sig.name, text, err)
        assert "Traceback" not in text + err and err.strip().splitlines()[-1].startswith("flexrt hil: interrupted")
        zero = torque_zero_after(out / "bus.log", NODE, t_signal)
        assert zero is not None and zero.held and zero.rpdos_after >= 3, (sig.name, zero)
        delays.append(zero.delay)
        with np.load(out / "plant.npz") as p:
            assert p["tau"][-1] == 0.0
        with np.load(out / "records.npz") as r:
            assert list(r["controlword"][-3:]) == [0x06, 0x00, 0x00]
    assert float(np.median(delays)) <= 0.100, delays


def test_sigkill_of_flexrt_hil_leaves_no_process_and_no_pm_qos_behind(tmp_path: Path) -> None:
    """SIGKILL of `flexrt hil` runs none of its exit paths: every child (hub, emulator, controller and the PM QoS
    guard) goes within a few seconds by PR_SET_PDEATHSIG (each through its own clean exit: the controller still
    writes its records), and CPU 0's resume latency is back to the value found."""
    qos = Path(CPU_RESUME_LATENCY.format(0))
    before = qos.read_text() if qos.exists() else None
    bench = in_control_after_stalls(tmp_path / "run")
    out = bench.out
    children = _descendants(bench.proc.pid)
    pids = {who: bench.pid(who) for who in PIDS}
    assert set(pids.values()) <= children and len(children) >= 3, (pids, children)
    bench.proc.kill()
    bench.proc.wait(10)
    end = time.monotonic() + 5.0
    while time.monotonic() < end and any(pid_alive(p) for p in children):
        time.sleep(0.05)
    assert not [p for p in children if pid_alive(p)]
    if before is not None:
        assert qos.read_text() == before
    # the controller's own exit path ran to its end: its stop sequence (torque 0) is in records.npz, timing.json
    # and its log are written, though a SIGTERM comes per thread of the dead parent (flexrt.rt.sighandlers)
    with np.load(out / "records.npz") as npz:
        k, u = npz["k"], npz["u"]
    assert (k >= 0).sum() > 300 and u[-1] == 0.0
    timing = json.loads((out / "timing.json").read_text())
    assert timing["end"] != "completed" and "flexrt run:" in (out / "controller.log").read_text()


def test_a_second_bench_refuses_and_the_first_runs_on(tmp_path: Path) -> None:
    """While a bench runs, a second `flexrt hil` and a `flexrt run` on the first one's bus refuse in one line
    naming the first's pid, exit 2, and write nothing; the first completes undisturbed, or (the two commands'
    start-up can starve a 2-core host) stops on a host stall it names as one."""
    first = HilProcess(tmp_path / "first", FIRST)
    assert first.wait_line("controller started"), first.text + first.err
    second = subprocess.run([sys.executable, "-m", "flexrt", "hil", str(CONFIG), "--duration", "1", "--out",
                             str(tmp_path / "second")], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert second.returncode == 2, (second.stdout, second.stderr)
    assert second.stderr.count("\n") == 1 and f"pid {first.proc.pid}" in second.stderr, second.stderr
    assert _nothing_in(tmp_path / "second")
    url = re.search(r"bus (remote:)?(ws://[0-9.:]+/)", first.text)
    assert url is not None
    master = subprocess.run([sys.executable, "-m", "flexrt", "run", str(CONFIG), "--interface", "remote",
                             "--channel", url.group(2), "--duration", "1", "--out", str(tmp_path / "master")],
                            cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert master.returncode == 2, (master.stdout, master.stderr)
    assert master.stderr.count("\n") == 1 and f"pid {first.proc.pid}" in master.stderr, master.stderr
    assert _nothing_in(tmp_path / "master")
    code = first.finish()
    timing = json.loads((tmp_path / "first" / "timing.json").read_text())
    if code != 0:  # starting two Python commands starved this 2-core host: a stall, which the bench must name
        assert "host stall" in first.err, (first.text, first.err)
        return
    assert timing["completed"] and timing["cycles"] + timing["skipped_periods"] == round(FIRST * 1000)


def test_hub_death_ends_the_controller_with_the_bus_error_code_and_its_records(tmp_path: Path) -> None:
    """The embedded hub killed under a running controller: the controller exits with BusError's code in one line
    (no traceback anywhere in the bench's output), after writing records.npz and timing.json."""
    bench = in_control_after_stalls(tmp_path / "run")
    out = bench.out
    os.kill(bench.pid("hub"), signal.SIGKILL)
    bench.finish()
    text, err = bench.text, bench.err
    assert "Traceback" not in text + err + (out / "controller.log").read_text()
    assert f"controller {BusError.exit_code}" in text, text
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "CAN bus lost during the run" in lines[0], err
    timing = json.loads((out / "timing.json").read_text())
    assert timing["error"].startswith("CAN bus lost during the run")
    with np.load(out / "records.npz") as r:
        assert (r["k"] >= 0).sum() > 200


def test_a_stop_after_a_host_stall_names_the_stall(tmp_path: Path) -> None:
    """The whole bench frozen for 60 ms (SIGSTOP of hub, emulator and controller; as a VM stall does, they come
    back some milliseconds apart, the drive first): the emulated drive's RPDO watchdog stops the run as a real
    drive's would, and the one-line message says it was a host stall, how long, and that both processes were
    frozen."""
    bench = in_control_after_stalls(tmp_path / "run")
    pids = {who: bench.pid(who) for who in PIDS}
    for p in pids.values():
        os.kill(p, signal.SIGSTOP)
    time.sleep(0.060)  # the stall itself
    for name in ("hub", "emulator"):
        os.kill(pids[name], signal.SIGCONT)
    time.sleep(0.020)  # time for the drive to take its turn first, on a busy host too
    os.kill(pids["controller"], signal.SIGCONT)
    bench.finish()
    text, err = bench.text, bench.err
    m = re.search(r"host stall of (\d+) ms at t=([0-9.]+) s: both processes were frozen; see README 'Real-time' "
                  r"\(EMCY from drive node 1: code 0x8250", err)
    assert m is not None, (text, err)
    assert 40 <= int(m.group(1)) <= 500 and 0.0 < float(m.group(2)) < 2.1, m.group(0)
    assert len(err.strip().splitlines()) == 1
