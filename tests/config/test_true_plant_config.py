"""The true plant's options in the config: a mistake inside ``plant:`` is one line naming the key."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from flexrt.config import load_config
from flexrt.config.trueplant import ModeConfig
from flexrt.errors import ConfigError


def _load(root: Path, tmp_path: Path, plant: str):
    (tmp_path / "default.yaml").write_text((root / "config" / "default.yaml").read_text())
    (tmp_path / "c.yaml").write_text(f"extends: default.yaml\nplant:\n{plant}")
    return load_config(tmp_path / "c.yaml")


@pytest.mark.parametrize(("plant", "message"), [
    ("  drive_train: {frequncy_ratio: 3.0}\n",
     "plant.drive_train.frequncy_ratio: unknown key (did you mean 'frequency_ratio'?)"),
    ("  link_mode:\n    frequency_hz: 120.0\n    dampin: 0.1\n",
     "plant.link_mode.dampin: unknown key (did you mean 'damping'?)"),
    ("  drive_train: {frequency_ratio: 3.0, frequency_hz: 100.0}\n",
     "plant.drive_train: give exactly one of frequency_ratio and frequency_hz"),
    ("  link_mode: {damping: 0.05}\n", "plant.link_mode: give exactly one of frequency_ratio and frequency_hz"),
    ("  drive_train: {frequency_ratio: 3.0, inertia_fraction: 1.0}\n",
     "plant.drive_train.inertia_fraction: must be in (0, 1), got 1.0"),
    ("  link_mode: {frequency_ratio: 3.0, inertia_fraction: 0.0}\n",
     "plant.link_mode.inertia_fraction: must be in (0, 1), got 0.0"),
    ("  delay_periods: -0.5\n", "plant.delay_periods: must be in [0, 100] periods, got -0.5"),
    ("  delay_periods: .nan\n", "plant.delay_periods: must be finite, got nan"),
    ("  drive_train: 3.0\n", "plant.drive_train: expected a mapping, got float"),
    ("  drive_train: {frequency_ratio: -3.0}\n", "plant.drive_train.frequency_ratio: must be in (0, 1000], got -3.0"),
    ("  torque_gain: 0.0\n", "plant.torque_gain: must be in (0, 100], got 0.0"),
    ("  encoder_noise: -1.0\n", "plant.encoder_noise: must be in [0, 1e6] counts, got -1.0"),
    ("  noise_seed: 1.5\n", "plant.noise_seed: expected an integer, got 1.5"),
])
def test_a_mistake_in_the_true_plant_is_one_line_naming_the_key(root: Path, tmp_path: Path, plant: str,
                                                               message: str) -> None:
    with pytest.raises(ConfigError) as e:
        _load(root, tmp_path, plant)
    assert str(e.value) == message
    assert "\n" not in str(e.value)


def test_the_options_load_as_written(root: Path, tmp_path: Path) -> None:
    cfg = _load(root, tmp_path, "  torque_gain: 0.7\n  delay_periods: 1.5\n  drive_train: {frequency_hz: 120.0}\n"
                                "  link_mode: {frequency_ratio: 2.5, damping: 0.05, inertia_fraction: 0.3}\n"
                                "  encoder_noise: 2\n  noise_seed: 5\n")
    p = cfg.plant
    assert (p.torque_gain, p.delay_periods, p.encoder_noise, p.noise_seed) == (0.7, 1.5, 2.0, 5)
    assert p.drive_train == ModeConfig(frequency_hz=120.0)  # damping 0.02, inertia_fraction 0.5 by default
    assert p.link_mode == ModeConfig(frequency_ratio=2.5, damping=0.05, inertia_fraction=0.3)
    assert load_config(root / "config" / "default.yaml").plant.drive_train is None


def test_the_cli_says_it_in_one_line_with_exit_2(root: Path, tmp_path: Path) -> None:
    (tmp_path / "default.yaml").write_text((root / "config" / "default.yaml").read_text())
    (tmp_path / "c.yaml").write_text("extends: default.yaml\nplant: {drive_train: {frequency_ratio: 3.0, "
                                     "frequency_hz: 100.0}}\n")
    for command in ("sim", "check", "hil"):
        r = subprocess.run([sys.executable, "-m", "flexrt", command, "c.yaml"], cwd=tmp_path, capture_output=True,
                           text=True, timeout=30.0, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})
        assert r.returncode == 2 and "Traceback" not in r.stderr, (command, r.stderr[-2000:])
        assert re.fullmatch(rf"flexrt {command}: plant\.drive_train: give exactly one of frequency_ratio and "
                            r"frequency_hz\n", r.stderr), (command, r.stderr)
