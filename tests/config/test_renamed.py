"""The old ``hil.X`` keys of the supervision and real-time settings: they load as the new keys, with one note per key
on stderr naming the new key; old and new in one file is a one-line error; every shipped config loads and checks."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from flexrt.config import from_mapping, load_config, to_mapping
from flexrt.config.extends import with_base
from flexrt.config.renamed import RENAMED
from flexrt.errors import ConfigError

GOOD = {"controllers": {"a": {"kind": "cfb_delta", "observer": {"design": {"radius": 400.0}}}}}
# a valid value for every moved key that differs from its default, so that a key dropped on the way shows
OLD_VALUES = {
    "deadline_fraction": 0.6, "max_missed": 7, "max_following_error": 0.3, "torque_actual_band": 0.2,
    "torque_actual_cycles": 4, "recovery_step": 0.02, "recovery_samples": 30, "recovery_gap": 3,
    "innovation_gate": 0.03, "innovation_growth": 2e-4, "max_sync_lateness": 0.0003, "frozen_samples": 6,
    "frozen_speed": 0.6, "position_limits": [-1.0, 1.0], "sdo_timeout": 0.7, "bootup_timeout": 2.0,
    "realtime": False, "cpu": 1, "bus_cpu": 0, "bus_priority": 50, "emulator_cpu": 0, "emulator_priority": 40,
    "cpu_latency_us": 0, "poll_cpus": [0],
}


def _new_form(old: dict[str, object]) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    for key, value in old.items():
        section, name = RENAMED[f"hil.{key}"].split(".")
        out.setdefault(section, {})[name] = value
    return out


def _flexrt(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "flexrt", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_every_moved_key_has_a_value_here() -> None:
    assert sorted(f"hil.{k}" for k in OLD_VALUES) == sorted(RENAMED)


def test_old_keys_load_as_the_new_ones() -> None:
    old = from_mapping({**GOOD, "hil": {"controller": "a", **OLD_VALUES}})
    new = from_mapping({**GOOD, "hil": {"controller": "a"}, **_new_form(OLD_VALUES)})
    assert old == new
    default = from_mapping(GOOD)
    for key, value in OLD_VALUES.items():  # each one really moved, and landed where RENAMED says
        section, name = RENAMED[f"hil.{key}"].split(".")
        got = getattr(getattr(new, section), name)
        assert got == (tuple(value) if isinstance(value, list) else value), key
        assert got != getattr(getattr(default, section), name), key


def test_old_keys_are_noted_once_per_key_on_stderr(tmp_path: Path, root: Path) -> None:
    (tmp_path / "old.yaml").write_text(yaml.safe_dump({**GOOD, "hil": {"duration": 3.0, **OLD_VALUES}}))
    # the same old keys twice in one process: the base file and the file extending it
    (tmp_path / "child.yaml").write_text("extends: old.yaml\nhil: {max_missed: 9, cpu: 0}\n")
    r = _flexrt("check", "--no-margins", "child.yaml", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stderr.splitlines() if line.startswith("note: ")]
    assert len(notes) == len(OLD_VALUES), r.stderr
    for key in OLD_VALUES:
        new = RENAMED[f"hil.{key}"]
        assert sum(f" hil.{key} is now {new} " in line for line in notes) == 1, (key, r.stderr)
    assert "Traceback" not in r.stderr


def test_an_old_key_in_a_file_overrides_the_new_key_of_the_file_it_extends(tmp_path: Path, root: Path) -> None:
    base = load_config(root / "config" / "default.yaml")
    (tmp_path / "default.yaml").write_text((root / "config" / "default.yaml").read_text())
    (tmp_path / "mine.yaml").write_text("extends: default.yaml\nhil: {cpu: 0, realtime: false, max_missed: 30}\n")
    mine = load_config(tmp_path / "mine.yaml")
    assert mine.realtime == dataclasses.replace(base.realtime, cpu=0, enabled=False)
    assert mine.supervision == dataclasses.replace(base.supervision, max_missed=30)
    assert mine.hil == base.hil


def test_main_s_default_config_in_the_old_form_loads_as_today_s(root: Path) -> None:
    """default.yaml as it was written before the move (every moved key under hil:) is the shipped default.yaml."""
    path = root / "config" / "default.yaml"
    data = with_base(yaml.safe_load(path.read_text()), path)
    supervision, realtime = data.pop("supervision"), data.pop("realtime")
    old = {**data, "hil": {**data["hil"], **supervision, "realtime": realtime.pop("enabled"), **realtime}}
    assert len(old["hil"]) > 10
    assert from_mapping(old, base=path.parent) == load_config(path)


@pytest.mark.parametrize(("old", "new"), [("max_missed", "supervision"), ("realtime", "realtime"),
                                          ("poll_cpus", "realtime")])
def test_old_and_new_key_in_one_file_is_an_error(old: str, new: str) -> None:
    new_name = RENAMED[f"hil.{old}"].split(".")[1]
    data = {**GOOD, "hil": {old: OLD_VALUES[old]}, new: {new_name: OLD_VALUES[old]}}
    with pytest.raises(ConfigError, match=rf"^hil\.{old}: the old name of {new}\.{new_name}, which is given too "
                                          rf"\(remove hil\.{old}\)$"):
        from_mapping(data)


def test_old_and_new_key_is_a_one_line_error_from_the_cli(tmp_path: Path) -> None:
    (tmp_path / "both.yaml").write_text(yaml.safe_dump({**GOOD, "hil": {"cpu": 1}, "realtime": {"cpu": 0}}))
    r = _flexrt("check", "both.yaml", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == [
        "flexrt check: hil.cpu: the old name of realtime.cpu, which is given too (remove hil.cpu)"], r.stderr


def test_the_resolved_config_uses_the_new_keys_only() -> None:
    data = to_mapping(from_mapping({**GOOD, "hil": dict(OLD_VALUES)}))
    assert set(data["hil"]) == {"controller", "duration", "status_period", "time_scale"}
    assert data["realtime"]["enabled"] is False and data["supervision"]["max_missed"] == 7


@pytest.mark.parametrize("name", sorted(p.name for p in (Path(__file__).parents[2] / "config").glob("*.yaml")))
def test_every_shipped_config_checks(name: str, root: Path) -> None:
    r = _flexrt("check", "--no-margins", str(root / "config" / name), cwd=root)
    assert r.returncode == 0, r.stderr
    assert "note:" not in r.stderr, r.stderr  # no shipped config uses an old key
    assert f"{name} is valid" in r.stdout


@pytest.mark.parametrize("profile", sorted(p.name for p in (Path(__file__).parents[2] / "config" / "drives")
                                           .glob("*.yaml")))
def test_every_shipped_drive_profile_loads_under_the_default_config(profile: str, root: Path) -> None:
    path = root / "config" / "default.yaml"
    data = with_base(yaml.safe_load(path.read_text()), path)
    # what each profile says the user must still supply (the nanotec one: its motor's torque constant)
    data["drive"] = {"profile": f"drives/{profile}", "rated_torque_mNm": 1000, "torque_constant": 0.1}
    try:
        cfg = from_mapping(data, base=path.parent)
    except ConfigError as e:
        if str(e).startswith("drive.eds: no such file"):
            pytest.skip(f"the profile's vendor file is not here: {e}")
        raise
    assert cfg.drive.profile == str((root / "config" / "drives" / profile).resolve())
