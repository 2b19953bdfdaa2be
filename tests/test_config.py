"""Config loading: typed values, dotted-path errors, and the CLI's one-line errors with exit code 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from flexrt.config import from_mapping, load_config
from flexrt.errors import ConfigError

GOOD = {"controllers": {"a": {"kind": "cfb_delta", "observer": {"design": {"radius": 400.0}}}}}


def _with(**patch):
    return {**GOOD, **patch}


def test_shipped_configs_load(root: Path) -> None:
    for path in sorted((root / "config").glob("*.yaml")):
        cfg = load_config(path)
        assert cfg.controllers, path


def test_numeric_strings_are_coerced() -> None:
    cfg = from_mapping(_with(plant={"I": "1.35e-4"}))
    assert cfg.plant.I == pytest.approx(1.35e-4)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (_with(plant={"stifness": 7.0}), "plant.stifness: unknown key"),
        (_with(plant={"substep": 10}), "plant.substep: unknown key (did you mean 'substeps'?)"),
        (_with(rate_hz="fast"), "rate_hz: expected a number, got 'fast'"),
        (_with(rate_hz=-1000), "rate_hz: must be in [1, 20000] Hz, got -1000.0"),
        (_with(plant={"substeps": 2.5}), "plant.substeps: expected an integer, got 2.5"),
        (_with(sensing={"quantise_link": "yes"}), "sensing.quantise_link: expected true or false, got 'yes'"),
        ({"controllers": {"a": {"kind": "pid", "observer": {"design": {}}}}},
         "controllers.a.kind: must be one of 'cfb_paper', 'cfb_delta', 'smc_backstepping', got 'pid'"),
        ({"controllers": {"a": {"kind": "cfb_delta", "k": [1, 2, -3, 4], "observer": {"design": {}}}}},
         "controllers.a.k[2]: must be in (0, 1e5), got -3.0"),
        ({"controllers": {"a": {"kind": "cfb_delta", "observer": {}}}},
         "controllers.a.observer: give exactly one of 'design' or 'gains'"),
        ({"controllers": {}}, "controllers: at least one controller is needed"),
        (_with(drive={"node_id": 200}), "drive.node_id: must be in [1, 127], got 200"),
        (_with(metrics={"window": [5.0, 2.0]}), "metrics.window: needs 0 <= start < end, got [5.0, 2.0]"),
        ({"controllers": {"a": {"kind": "cfb_delta", "observer": {"design": {"pattern": "explicit",
                                                                           "poles": [-1, -2]}}}}},
         "controllers.a.observer.design.poles: needs 5 poles, got 2"),
        ([1, 2], "config: expected a mapping, got list"),
        (_with(realtime={"poll_cpus": list(range(2000))}), "realtime.poll_cpus: at most 1024 entries, got 2000"),
        ({"controllers": {f"c{i}": GOOD["controllers"]["a"] for i in range(33)}},
         "controllers: at most 32 (each is simulated side by side), got 33"),
        (_with(bus={"options": {"a": [[[[[[[[[1]]]]]]]]]}}),
         "bus.options: nested more than 8 levels deep (at bus.options.a[0][0][0][0][0][0][0])"),
        (_with(bus={"options": {"when": float("nan")}}), "bus.options.when: must be finite, got nan"),
        (_with(plant={"K": 10**400}), "plant.K: must be finite, got an integer of 401 digits"),
    ],
)
def test_config_errors_name_the_key(data, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        from_mapping(data)
    assert str(e.value) == message


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexrt", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=60, env={"PYTHONPATH": str(cwd), "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("controllers:\n  a: {kind: cfb_delta, observer: {design: {}}}\nplant: {stifness: 1}\n",
         "plant.stifness: unknown key"),
        ("rate_hz: [1]\n", "rate_hz: expected a number, got [1]"),
        ("rate_hz: -5\n", "rate_hz: must be in [1, 20000] Hz, got -5.0"),
        ("plant: {I: 1\n", "invalid YAML"),
    ],
)
def test_cli_config_error_is_one_line_exit_2(tmp_path: Path, root: Path, text: str, message: str) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    for cmd in ("sim", "check"):
        r = _cli(cmd, str(cfg), cwd=root)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], r.stderr
        assert "Traceback" not in r.stderr


def test_cli_missing_file(root: Path) -> None:
    r = _cli("check", "does/not/exist.yaml", cwd=root)
    assert r.returncode == 2 and "cannot read" in r.stderr and "Traceback" not in r.stderr
