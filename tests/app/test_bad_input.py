"""Every bad input is one line on stderr and exit 2, with no traceback, no hang and no run folder (issue 9, item 7).

The real CLI in a subprocess with a timeout (a hang fails the test), from an empty working folder (so that a default
``runs/...`` folder would show), with ``--out`` inside it for the commands that write one. ``hil`` must refuse at
load, before it starts a bus or a process: it is held to a few seconds.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

TIMEOUT = 30.0  # [s] per command: a refused input takes ~0.2 s; a hang is a defect
HIL_REFUSAL = 10.0  # [s] for hil to refuse at load (a bench would need its processes' imports first)

AFTER_A = "\n  # design E"  # what follows design A's observer in config/default.yaml
DESIGN = "design: {channel: 4, pattern: butterworth, radius: 400.0}" + AFTER_A
GAINS = "gains: {L: [%s, 983.0, 12.36, 1079.0], mu1: [%s, 0.42, 0.38, 0.39], mu2: [0.12, 41.0, 0.39, 293.0]}" + AFTER_A


def _bomb(levels: int = 9) -> str:
    """A "billion laughs" mapping: 10^levels strings once the aliases are expanded."""
    lines = ["    l0: &l0 [ha, ha, ha, ha, ha, ha, ha, ha, ha, ha]"]
    lines += [f"    l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]" for i in range(1, levels)]
    return "bus:\n  interface: auto\n  options:\n" + "\n".join(lines) + "\n"


def _bomb_flow(levels: int = 9) -> str:
    """The same bomb as one flow list that defines its own anchors."""
    items = ["&l0 [ha, ha, ha, ha, ha, ha, ha, ha, ha, ha]"]
    items += [f"&l{i} [{', '.join([f'*l{i - 1}'] * 10)}]" for i in range(1, levels)]
    return "[" + ", ".join(items) + "]"


# name -> (edit of config/default.yaml's text, text the one line must hold)
EDITS: dict[str, tuple[Callable[[str], str], str]] = {
    "yaml bomb under bus.options": (lambda t: t.replace("bus: {interface: auto}\n", _bomb()),
                                    "bus.options: too large: more than 1000 values"),
    "recursive alias under bus.options": (lambda t: t.replace("bus: {interface: auto}",
                                                              "bus: {interface: auto, options: &o {x: *o}}"),
                                          "bus.options: nested more than 8 levels deep"),
    "yaml bomb in a number field": (lambda t: t.replace("rate_hz: 1000", "rate_hz: " + _bomb_flow()),
                                    "rate_hz: expected a number, got [["),
    "deep nesting": (lambda t: t.replace("bus: {interface: auto}",
                                         "bus: {interface: auto, options: {a: " + "[" * 3000 + "]" * 3000 + "}}"),
                     "invalid YAML (exceeded maximum nesting depth)"),
    "nan in observer.gains.L": (lambda t: t.replace(DESIGN, GAINS % (".nan", "0.45")),
                                "controllers.design_a.observer.gains.L[0]: must be finite, got nan"),
    "nan in observer.gains.mu1": (lambda t: t.replace(DESIGN, GAINS % ("0.81", ".nan")),
                                  "controllers.design_a.observer.gains.mu1[0]: must be finite, got nan"),
    "inf in plant.K": (lambda t: t.replace("K: 7.47", "K: .inf"), "plant.K: must be finite, got inf"),
    "nan pole": (lambda t: t.replace(DESIGN, "design: {pattern: explicit, poles: ['nan+1j', -1, -2, -3, -4]}"
                                     + AFTER_A),
                 "controllers.design_a.observer.design.poles[0]: must be finite"),
    "kappa 1e9": (lambda t: t.replace("kappa: 0.01", "kappa: 1.0e9"),
                  "controllers.design_a.kappa: must be in [0, 1e6] 1/s^2, got 1000000000.0"),
    "filter wn 1e9": (lambda t: t.replace("wn: 800.0", "wn: 1.0e9"),
                      "controllers.design_a.filter.wn: must be in (0, 3141.59] rad/s (nyquist = pi x rate_hz)"),
    "observer radius 1e9": (lambda t: t.replace("radius: 400.0}" + AFTER_A, "radius: 1.0e9}" + AFTER_A),
                            "controllers.design_a.observer.design.radius: must be in (0, 3141.59] rad/s"),
    "torque low-pass 1e9": (lambda t: t.replace("torque_lowpass: 1000.0", "torque_lowpass: 1.0e9"),
                            "controllers.design_a.torque_lowpass: must be in (0, 3141.59] rad/s"),
    "initial state 1e300": (lambda t: t.replace("initial_state: [0.0, 0.0, 0.0, 0.0]",
                                                "initial_state: [1.0e300, 0.0, 0.0, 0.0]"),
                            "plant.initial_state[0]: must be in [-100, 100] rad, got 1e+300"),
    "a 400-digit integer": (lambda t: t.replace("rate_hz: 1000", "rate_hz: 1" + "0" * 400),
                            "rate_hz: must be finite, got an integer of 401 digits"),
    "hil.duration of a year": (lambda t: t.replace("hil: {controller: robust_link, duration: 20.0",
                                                   "hil: {controller: robust_link, duration: 3.0e7"),
                               "hil.duration: must be in (0, 3600] s, got 30000000.0"),
    "a run name that climbs out of runs/": (lambda t: t.replace("name: default", "name: ../../x"), "name: must be"),
    "a NUL in drive.profile": (lambda t: t.replace("drive:\n", 'drive:\n  profile: "a\\0b"\n', 1),
                               "drive.profile: not a usable path (embedded null byte)"),
    "a misspelt bus interface": (lambda t: t.replace("bus: {interface: auto}", "bus: {interface: sockettcan}"),
                                 "bus.interface: unknown python-can interface 'sockettcan' (auto, or one of "),
}
NOT_CHECKED_BY = {"a misspelt bus interface": ("check", "sim")}  # the offline commands open no bus


def _cli(cwd: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    root = Path(__file__).resolve().parents[2]
    return subprocess.run([sys.executable, "-m", "flexrt", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=TIMEOUT, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin", **(env or {})})


def _refused(cwd: Path, message: str, *args: str, env: dict[str, str] | None = None) -> None:
    """The command ends with exit 2 and exactly one stderr line holding ``message``, and leaves no folder."""
    before = set(cwd.iterdir())
    r = _cli(cwd, *args, env=env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (args, r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(lines) == 1 and message in lines[0], (args, r.stderr[-2000:])
    assert set(cwd.iterdir()) == before, f"{args}: left {sorted(set(cwd.iterdir()) - before)}"


@pytest.mark.parametrize("name", list(EDITS))
def test_a_bad_config_is_one_line_on_sim_check_and_hil(root: Path, tmp_path: Path, name: str) -> None:
    edit, message = EDITS[name]
    text = (root / "config" / "default.yaml").read_text()
    edited = edit(text)
    assert edited != text, "the edit no longer applies to config/default.yaml"
    (tmp_path / "bad.yaml").write_text(edited)
    for command, *args in (("check",), ("sim", "--no-plots"), ("sim", "--out", "out"), ("hil", "--out", "out"),
                           ("hil",), ("run", "--out", "out"), ("probe",), ("identify", "--out", "out")):
        if command not in NOT_CHECKED_BY.get(name, ()):
            _refused(tmp_path, message, command, "bad.yaml", *args)


@pytest.mark.parametrize(("raw", "message"), [
    (b"name: x\nrate_hz: \xff\xfe\n", "bad.yaml: line 2: not UTF-8 text (byte 0xFF at offset 17)"),
    (b"# " + b"x" * (256 << 10) + b"\n", "bad.yaml: too large (more than 256 KiB)"),
    (b"bus: {options: {a: [" + b"1, " * 87000 + b"1]}}\n", "bus.options: too large: more than 1000 values"),
])
def test_a_file_that_is_no_config_is_one_line(tmp_path: Path, raw: bytes, message: str) -> None:
    (tmp_path / "bad.yaml").write_bytes(raw)
    for cmd in ("check", "sim", "hil", "run", "probe"):
        _refused(tmp_path, message, cmd, "bad.yaml")


@pytest.mark.parametrize(("args", "message"), [
    (("hil", "--duration", "-1"), "--duration: must be in (0, 3600] s, got -1.0"),
    (("hil", "--duration", "nan"), "--duration: must be finite, got nan"),
    (("hil", "--duration", "inf"), "--duration: must be finite, got inf"),
    (("hil", "--duration", "1e9"), "--duration: must be in (0, 3600] s"),
    (("hil", "--duration", "soon"), "--duration: invalid float value: 'soon'"),
    (("hil", "--time-scale", "nan"), "--time-scale: must be finite, got nan"),
    (("hil", "--time-scale", "5"), "--time-scale: slowing the bench down needs emulator.clock: sync"),
    (("run", "--duration", "0"), "--duration: must be in (0, 3600] s, got 0.0"),
    (("run", "--duration", "nan"), "--duration: must be finite, got nan"),
    (("sim", "--spread", "nan"), "--spread: must be finite, got nan"),
    (("sim", "--monte-carlo", "0"), "--monte-carlo: must be in [1, 100000] plants, got 0"),
    (("sim", "--monte-carlo", "1000000000"), "--monte-carlo: must be in [1, 100000] plants"),
    (("sim", "--seed", "-1"), "--seed: must be in [0, 4294967295], got -1"),
    (("probe", "--bitrate", "0"), "--bitrate: must be in [1000, 1e7] bit/s, got 0.0"),
])
def test_a_bad_flag_is_one_line_and_leaves_no_folder(root: Path, tmp_path: Path, args: tuple[str, ...],
                                                     message: str) -> None:
    cfg = str(root / "config" / "default.yaml")
    command, *flags = args
    out = [] if command == "probe" else ["--out", "out"]
    _refused(tmp_path, message, command, cfg, *flags, *out)
    if out:
        _refused(tmp_path, message, command, cfg, *flags)  # the default runs/<name>-... folder neither


@pytest.mark.parametrize("command", ["sim", "hil", "run"])
def test_an_unusable_out_is_one_line(root: Path, tmp_path: Path, command: str) -> None:
    cfg = str(root / "config" / "default.yaml")
    (tmp_path / "a-file").write_text("")
    _refused(tmp_path, "--out: a-file exists and is not a folder", command, cfg, "--out", "a-file")
    _refused(tmp_path, "--out: cannot create a-file/run: ", command, cfg, "--out", "a-file/run")
    _refused(tmp_path, "--out: cannot create /proc/flexrt-run", command, cfg, "--out", "/proc/flexrt-run")


def test_hil_refuses_at_load_before_any_process(root: Path, tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text((root / "config" / "default.yaml").read_text().replace("K: 7.47", "K: .nan"))
    r = subprocess.run([sys.executable, "-m", "flexrt", "hil", "bad.yaml", "--out", "out"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=HIL_REFUSAL,
                       env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 2 and r.stdout == "", r.stdout  # "flexrt hil: bus ..." would be the bench starting
    assert not (tmp_path / "out").exists()


def test_a_second_bench_leaves_no_folder(root: Path, tmp_path: Path) -> None:
    """Refused by the bench lock after every input was valid: the run never started, its folder is removed."""
    from flexrt.app.supervision.claims import BENCH
    from flexrt.rt.lock import acquire

    locks = tmp_path / "locks"
    locks.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    held = acquire(BENCH, locks)
    try:
        _refused(work, "another bench is running on this machine", "hil", str(root / "config" / "default.yaml"),
                 "--out", "a/b", env={"XDG_RUNTIME_DIR": str(locks)})
    finally:
        held.release()
