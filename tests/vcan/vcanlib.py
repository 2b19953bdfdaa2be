"""Shared helpers of the vcan tier (the test modules import them; the fixture is in conftest.py): candump
capture, the bench processes, can-utils, output folders.

Everything here runs where a real SocketCAN ``vcan0`` is up (normally inside the micro-VM of ``scripts/vcan-vm``).
Outputs go to ``runs/vcan/<name>`` (a ``--rwdir`` in CI) or, if that is not writable, a pytest tmp folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from flexrt.app.supervision.processes import Child

ROOT = Path(__file__).resolve().parents[2]
CHANNEL = os.environ.get("FLEXRT_VCAN_CHANNEL", "vcan0")
IN_VM = os.environ.get("VCAN_VM_GUEST") == "1"
CONFIG = ROOT / "config" / "default.yaml"
# Slow motion for the TCG micro-VM: one SYNC -> TPDO round trip there is ~5 ms median (p99.9 ~60 ms), so a
# 40 ms wall period with the 0.75 deadline leaves no or very few misses.
TIME_SCALE = float(os.environ.get("FLEXRT_VCAN_TIME_SCALE", "40"))
MARKER_ID = 0x5A5  # candump start-up marker (sent before any bench process runs)
CANDUMP_RE = re.compile(r"^\((\d+\.\d{6})\) (\S+) ([0-9A-F]{3}|[0-9A-F]{8})#(R|[0-9A-F]*)(?: [TR])?$")
CAN_ERR_FLAG = 0x20000000


def iface_up(name: str = CHANNEL) -> bool:
    try:
        with open(f"/sys/class/net/{name}/flags") as f:
            return bool(int(f.read().strip(), 0) & 1)
    except OSError:
        return False


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found on PATH; install the vcan tier's packages: scripts/install-vm-deps")
    return path


def out_dir(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    """``runs/vcan/<name>`` (fresh) if writable, else a pytest tmp folder."""
    base = ROOT / "runs" / "vcan"
    try:
        base.mkdir(parents=True, exist_ok=True)
        probe = base / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError:
        return tmp_path_factory.mktemp(name)
    d = base / name
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    return d


def child_env(out: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONUNBUFFERED"] = "1"
    # $HOME is read-only in the VM: give matplotlib a cache it can keep (font cache built once, ~20 s there)
    mpl = out.parent / ".mplconfig"
    try:
        mpl.mkdir(parents=True, exist_ok=True)
        env.setdefault("MPLCONFIGDIR", str(mpl))
    except OSError:
        pass
    return env


# ------------------------------------------------------------------------------------------------ candump


@dataclass(frozen=True)
class Frame:
    ts: float
    can_id: int  # 11/29-bit identifier (flags stripped)
    data: bytes
    extended: bool = False
    error: bool = False
    remote: bool = False

    @property
    def key(self) -> tuple[int, bool, bool, bytes]:
        return (self.can_id, self.extended, self.error, self.data)


@dataclass(frozen=True)
class LinkFrame:
    """The drive's TPDO that carries the link position in the config's ``drive.pdo_layout`` (TPDO3 in the
    standard layout, the 8-byte TPDO1 in the compact one): the last frame of every sample."""

    cob_id: int
    dlc: int
    _unpack: Callable[[bytes], tuple[int, ...]]
    _slot: int

    def matches(self, f: Frame) -> bool:
        return f.can_id == self.cob_id and not f.extended and not f.error and len(f.data) == self.dlc

    def counts(self, f: Frame) -> int:
        """The link position [counts] a well-formed frame carries."""
        return self._unpack(f.data)[self._slot]


def link_frame(config: Path = CONFIG) -> LinkFrame:
    from flexrt.config import load_config
    from flexrt.master import pdomap

    cfg = load_config(config)
    pdo = next(p for p in pdomap.sample_pdos(cfg.drive.node_id, cfg.drive.pdo_layout) if pdomap.Q2 in p.fields)
    assert pdo.layout is not None
    return LinkFrame(pdo.cob_id, pdo.layout.size, pdo.layout.unpack, pdo.fields.index(pdomap.Q2))


def skipped_control_periods(rec: dict[str, Any]) -> int:
    """Check that every control period of a run's records.npz is accounted for, and count the skipped ones.

    A control period is either a row (its ``k``) or a period the loop skipped after an overrun (a VM stall longer
    than a period): ``k`` starts at 0 and strictly increases, and each gap in it is exactly the ``skipped`` count
    recorded on the row after the gap. Returns the number of skipped control periods."""
    import numpy as np

    rows = np.nonzero(rec["k"] >= 0)[0]
    assert len(rows) > 0, "no control rows"
    k = rec["k"][rows]
    assert k[0] == 0, k[:5]
    gaps = np.diff(k) - 1
    assert (gaps >= 0).all(), "k goes back"
    assert list(gaps) == list(rec["skipped"][rows[1:]]), "a gap in k that the loop did not count as skipped"
    return int(gaps.sum())


def parse_candump_line(line: str) -> tuple[str, Frame]:
    m = CANDUMP_RE.match(line.strip())
    assert m, f"not a candump -L line: {line!r}"
    stamp, iface, ident, data = m.groups()
    raw = int(ident, 16)
    extended = len(ident) == 8
    error = extended and bool(raw & CAN_ERR_FLAG)
    can_id = raw & (0x1FFFFFFF if extended else 0x7FF)
    if error:
        can_id = raw & ~CAN_ERR_FLAG
    remote = data == "R"
    return iface, Frame(float(stamp), can_id, b"" if remote else bytes.fromhex(data), extended and not error,
                        error, remote)


DROPCOUNT = re.compile(r"DROPCOUNT: dropped \d+ CAN frames? on '[^']*' socket \(total drops (\d+)\)")


def capture_drops(path: Path) -> int:
    """The frames candump's socket dropped (``candump -d``: its last ``DROPCOUNT`` line's total; 0 without one)."""
    totals = [int(m.group(1)) for m in DROPCOUNT.finditer(path.read_text())]
    return totals[-1] if totals else 0


def read_log(path: Path) -> list[Frame]:
    frames = []
    for line in path.read_text().splitlines():
        if line.strip() and not line.startswith("DROPCOUNT"):
            iface, fr = parse_candump_line(line)
            assert iface == CHANNEL, line
            frames.append(fr)
    return frames


class Candump:
    """``candump -L [-e] vcan0`` into a file, started and confirmed capturing before the caller goes on."""

    def __init__(self, path: Path, errors: bool = False) -> None:  # -d: the socket's drops are said (capture_drops)
        self.path = path
        self.errors = errors
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> Candump:
        import can

        # "#FFFFFFFF": error frames too (CAN_RAW_ERR_FILTER), printed as 2000xxxx#... lines
        cmd = [tool("candump"), "-L", "-d", f"{CHANNEL},0:0,#FFFFFFFF" if self.errors else CHANNEL]
        self._f = open(self.path, "w")
        self.proc = subprocess.Popen(cmd, stdout=self._f, stderr=subprocess.DEVNULL)
        marker = can.Message(arbitration_id=MARKER_ID, data=b"MARK", is_extended_id=False)
        with can.Bus(interface="socketcan", channel=CHANNEL) as bus:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                bus.send(marker, timeout=1.0)
                time.sleep(0.2)
                if f"{MARKER_ID:03X}#" in self.path.read_text():
                    break
            else:
                self.stop()
                pytest.fail("candump never captured the marker frame")
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            time.sleep(0.5)  # let it write the last frames
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        with contextlib.suppress(Exception):
            self._f.close()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def frames(self) -> list[Frame]:
        """The captured frames (start-up marker dropped) in kernel-stamp order.

        The kernel hands a frame to its sockets one after another in one receive pass, which a real-time process
        woken by an earlier socket may preempt. So a socket can read a frame's answer before the frame (seen in
        CI: candump, and once the bench's logger, read a TPDO1 before the SYNC it answered, stamped earlier).
        Each frame has one stamp, taken before that pass: stamp order is the bus's order."""
        frames = [f for f in read_log(self.path) if f.can_id != MARKER_ID or f.extended]
        return sorted(frames, key=lambda f: f.ts)  # stable: frames with one stamp keep their order


# ------------------------------------------------------------------------------------------------ processes


class Proc(Child):
    """The bench's own :class:`flexrt.app.bench.hil.Child` (own process group, output into a log file and kept as
    lines), with this tier's environment and a wait for a line."""

    def __init__(self, name: str, cmd: list[str], log: Path, env: dict[str, str]) -> None:
        super().__init__(name, cmd, log)
        self.env = env

    def start(self) -> Proc:  # type: ignore[override]
        super().start(self.env)
        return self

    def wait_line(self, needle: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(needle in line for line in self.lines):
                return True
            if self.proc is not None and self.proc.poll() is not None:
                time.sleep(0.2)
                return any(needle in line for line in self.lines)
            time.sleep(0.1)
        return False

    def wait(self, timeout: float) -> int | None:
        rc = super().wait(timeout)
        if rc is not None and self._thread is not None:
            self._thread.join(5)  # every line of its output read
        return rc

    def stop(self, timeout: float = 20.0) -> int | None:  # type: ignore[override]
        return super().stop(signal.SIGINT, timeout)

    @property
    def text(self) -> str:
        return "\n".join(self.lines)


def write_config(out: Path, duration: float, time_scale: float = TIME_SCALE) -> Path:
    """config/default.yaml with the sync clock, ``time_scale`` and ``duration`` [s] of control."""
    import yaml

    from flexrt.config import load_config, to_mapping, validate

    cfg = load_config(CONFIG)
    cfg = dataclasses.replace(cfg, emulator=dataclasses.replace(cfg.emulator, clock="sync"),
                              hil=dataclasses.replace(cfg.hil, duration=duration, time_scale=time_scale))
    cfg = validate(cfg)
    path = out / "config.yaml"
    path.write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    return path


@dataclass
class MiniBench:
    """Emulator + controller as processes on vcan0 (what ``flexrt hil`` starts, without its report)."""

    out: Path
    emulator: Proc
    controller: Proc
    codes: dict[str, int | None]
    control_started: bool

    def timing(self) -> dict[str, Any]:
        return json.loads((self.out / "timing.json").read_text())

    def records(self) -> dict[str, Any]:
        import numpy as np

        with np.load(self.out / "records.npz") as r:
            return {k: r[k] for k in r.files}

    def plant(self) -> dict[str, Any]:
        import numpy as np

        with np.load(self.out / "plant.npz") as p:
            return {k: p[k] for k in p.files}


def run_mini_bench(out: Path, duration: float, during: Callable[[MiniBench], None] | None = None,
                   time_scale: float = TIME_SCALE) -> MiniBench:
    """Start the emulator (sync clock), then the controller; once control runs call ``during``; wait; stop."""
    cfg = write_config(out, duration, time_scale)
    env = child_env(out)
    py = sys.executable
    emu = Proc("emulator", [py, "-m", "emulator", str(cfg), "--interface", "socketcan", "--channel", CHANNEL,
                            "--clock", "sync", "--record", str(out / "plant.npz")], out / "emulator.log", env)
    ctl = Proc("controller", [py, "-m", "flexrt", "run", str(cfg), "--out", str(out), "--interface", "socketcan",
                              "--channel", CHANNEL, "--duration", repr(duration)], out / "controller.log", env)
    bench = MiniBench(out, emu, ctl, {}, False)
    try:
        emu.start()
        assert emu.wait_line("flexrt-emulator: ready", 120), f"emulator not ready: {emu.text[-2000:]}"
        ctl.start()
        # "drive node 1 up" comes after the SDO bring-up; the enabling handshake takes a few periods more
        bench.control_started = ctl.wait_line("drive node", 180) and ctl.proc.poll() is None
        if during is not None and bench.control_started:
            time.sleep(8 * time_scale * 1e-3 + 1.0)
            during(bench)
        rc = ctl.wait(duration * time_scale + 120)
        bench.codes["controller"] = rc if rc is not None else ctl.stop()
    finally:
        bench.codes.setdefault("controller", ctl.stop())
        bench.codes["emulator"] = emu.stop()
    return bench


@contextlib.contextmanager
def cangen(*args: str) -> Iterator[subprocess.Popen]:
    """A bounded cangen (``-n`` must be among ``args``) on vcan0, waited for on exit."""
    assert "-n" in args, "floods must be bounded"
    proc = subprocess.Popen([tool("cangen"), CHANNEL, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        yield proc
    finally:
        try:
            proc.wait(120)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
