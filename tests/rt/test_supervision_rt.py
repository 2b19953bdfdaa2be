"""Process supervision pieces of rt/, with real processes: the PM QoS guard outlives a SIGKILLed owner and puts
the value found back; a child tied to its parent dies with it; a claim refuses a second holder and dies with the
first."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexrt.rt.lock import Claimed, acquire, claim, holder_of, lock_path

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (not yet reaped by its new parent) is gone for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _gone_within(pid: int, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if not _alive(pid):
            return True
        time.sleep(0.02)
    return not _alive(pid)


def _owner(code: str) -> subprocess.Popen:
    """A Python process running ``code``, which prints ``in`` when it is where the test wants it."""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=ENV)
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    assert line.startswith("in"), line
    return proc


def test_polling_idle_is_restored_when_its_owner_is_killed(tmp_path: Path) -> None:
    (tmp_path / "cpu0").write_text("0\n")
    (tmp_path / "cpu1").write_text("20\n")
    path = str(tmp_path / "cpu{}")
    owner = _owner(f"""
import time
from flexrt.rt.process import polling_idle
with polling_idle([0, 1], print, {path!r}) as done:
    print("in", done, flush=True)
    time.sleep(60)
""")
    assert (tmp_path / "cpu0").read_text() == "n/a" and (tmp_path / "cpu1").read_text() == "n/a"
    owner.kill()  # SIGKILL: no exit path of the owner runs
    owner.wait(5)
    end = time.monotonic() + 5.0
    restored = ("0", "20")
    while time.monotonic() < end and ((tmp_path / "cpu0").read_text(), (tmp_path / "cpu1").read_text()) != restored:
        time.sleep(0.02)  # (a read between the guard's truncate and write sees "")
    assert (tmp_path / "cpu0").read_text() == "0" and (tmp_path / "cpu1").read_text() == "20"


def test_a_tied_child_dies_with_its_killed_parent() -> None:
    parent = _owner("""
import subprocess, sys, time
from flexrt.rt.lifeline import parent_death_preexec
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], preexec_fn=parent_death_preexec())
print("in", child.pid, flush=True)
time.sleep(60)
""")
    assert parent.stdout is not None
    # the line was read by _owner; ask /proc for the child instead
    children = Path(f"/proc/{parent.pid}/task/{parent.pid}/children").read_text().split()
    assert len(children) == 1
    child = int(children[0])
    assert _alive(child)
    parent.kill()
    parent.wait(5)
    assert _gone_within(child, 2.0)


def test_a_child_whose_parent_is_already_gone_does_not_start(tmp_path: Path) -> None:
    """The race between fork and prctl: a parent pid that is not ours -> the child exits before exec."""
    from flexrt.rt import lifeline

    marker = tmp_path / "ran"
    tie = lifeline.parent_death_preexec()
    real = os.getpid
    try:
        os.getpid = lambda: 1  # type: ignore[assignment] - as if our parent were someone else
        tie = lifeline.parent_death_preexec()
    finally:
        os.getpid = real  # type: ignore[assignment]
    proc = subprocess.run([sys.executable, "-c", f"open({str(marker)!r}, 'w')"], preexec_fn=tie, timeout=30)
    assert proc.returncode == lifeline.PARENT_GONE_EXIT and not marker.exists()


def test_a_claim_refuses_a_second_holder_and_names_the_first(tmp_path: Path) -> None:
    holder = _owner(f"""
import time
from pathlib import Path
from flexrt.rt.lock import claim
with claim("bench", Path({str(tmp_path)!r})):
    print("in", flush=True)
    time.sleep(60)
""")
    with pytest.raises(Claimed) as e:
        acquire("bench", tmp_path)
    assert e.value.holder == holder.pid and holder_of(lock_path("bench", tmp_path)) == holder.pid
    holder.send_signal(signal.SIGKILL)  # no clean-up: the kernel drops the flock
    holder.wait(5)
    with claim("bench", tmp_path) as held:
        assert holder_of(held.path) == os.getpid()
    assert not lock_path("bench", tmp_path).exists()  # a release leaves no file behind
    with claim("bench", tmp_path):  # released on the way out
        pass


def test_a_claim_survives_releases_racing_with_it(tmp_path: Path) -> None:
    """Two processes taking and releasing one claim as fast as they can: never both hold it (the release removes
    the file; a taker that locked a removed file starts again)."""
    code = f"""
import os, sys, time
from pathlib import Path
from flexrt.rt.lock import Claimed, acquire
d = Path({str(tmp_path)!r})
held = 0
end = time.monotonic() + 1.5
while time.monotonic() < end:
    try:
        c = acquire("race", d)
    except Claimed:
        continue
    marker = d / "inside"
    assert not marker.exists(), "two holders at once"
    marker.write_text(str(os.getpid()))
    marker.unlink()
    held += 1
    c.release()
print(held)
"""
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=ENV) for _ in range(2)]
    outs = [p.communicate(timeout=30) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert all(int(out) > 0 for out, _ in outs), outs
