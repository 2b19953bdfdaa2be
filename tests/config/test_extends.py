"""``extends:``: a config as its differences from another in the same folder (flexrt/config/extends.py)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from flexrt.config import load_config
from flexrt.config.extends import merged
from flexrt.errors import ConfigError


def _write(folder: Path, name: str, text: str) -> Path:
    p = folder / name
    p.write_text(text)
    return p


def test_mappings_merge_at_any_depth_and_other_values_replace() -> None:
    base = {"a": {"b": {"c": 1, "d": 2}, "e": [1, 2]}, "f": 1}
    over = {"a": {"b": {"c": 3}, "e": [9]}, "g": None}
    assert merged(base, over) == {"a": {"b": {"c": 3, "d": 2}, "e": [9]}, "f": 1, "g": None}
    assert base == {"a": {"b": {"c": 1, "d": 2}, "e": [1, 2]}, "f": 1}  # the base is not changed


def test_two_encoder_is_default_with_three_changes(root: Path) -> None:
    default = load_config(root / "config" / "default.yaml")
    two = load_config(root / "config" / "two_encoder.yaml")
    assert (two.name, two.drive.pdo_layout, two.hil.controller) == ("two_encoder", "compact_dual", "robust_dual")
    same = dataclasses.replace(two, name=default.name, drive=dataclasses.replace(two.drive, pdo_layout="compact"),
                               hil=dataclasses.replace(two.hil, controller="robust_link"))
    assert same == default


def test_a_chain_merges_in_order_and_a_controller_changes_one_gain(tmp_path: Path, root: Path) -> None:
    default = (root / "config" / "default.yaml").read_text()
    _write(tmp_path, "base.yaml", default)
    _write(tmp_path, "mid.yaml", "extends: base.yaml\nrate_hz: 500\ncontrollers:\n  design_a: {kappa: 0.02}\n")
    top = _write(tmp_path, "top.yaml", "extends: mid.yaml\nname: top\nduration: 4.0\n")
    cfg = load_config(top)
    ref = load_config(tmp_path / "base.yaml")
    assert (cfg.name, cfg.rate_hz, cfg.duration) == ("top", 500, 4.0)
    a, ref_a = cfg.controllers["design_a"], ref.controllers["design_a"]
    assert a.kappa == 0.02 and a.k == ref_a.k and a.observer == ref_a.observer
    assert set(cfg.controllers) == set(ref.controllers)


@pytest.mark.parametrize(("files", "message"), [
    ({"c.yaml": "extends: nothere.yaml\n"}, "extends: cannot read nothere.yaml (No such file or directory)"),
    ({"c.yaml": "extends: c.yaml\n"}, "extends: c.yaml extends itself (c.yaml -> c.yaml)"),
    ({"c.yaml": "extends: d.yaml\n", "d.yaml": "extends: c.yaml\n"},
     "extends: c.yaml extends itself (c.yaml -> d.yaml -> c.yaml)"),
    ({"c.yaml": "extends: sub/d.yaml\n", "sub/d.yaml": "name: x\n"}, "extends: sub/d.yaml must be a config in the "
     "same folder as c.yaml"),
    ({"c.yaml": "extends: [a.yaml]\n"}, "extends: expected a config file name, got ['a.yaml']"),
    ({"c.yaml": "extends: d.yaml\n", "d.yaml": "- 1\n"}, "extends: d.yaml is not a mapping of config sections"),
])
def test_bad_extends_is_one_line(tmp_path: Path, files: dict[str, str], message: str) -> None:
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        _write(tmp_path, name, text)
    with pytest.raises(ConfigError) as e:
        load_config(tmp_path / "c.yaml")
    assert str(e.value).startswith(message)


def test_a_typo_in_the_extending_file_names_its_key(tmp_path: Path, root: Path) -> None:
    _write(tmp_path, "base.yaml", (root / "config" / "default.yaml").read_text())
    c = _write(tmp_path, "c.yaml", "extends: base.yaml\ndrive: {pdo_layuot: compact_dual}\n")
    r = subprocess.run([sys.executable, "-m", "flexrt", "check", str(c)], capture_output=True, text=True,
                       cwd=root, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "flexrt check: drive.pdo_layuot: unknown key (did you mean 'pdo_layout'?)"]
