"""The shipped configs as a package's data: ``flexrt init DIR`` copies them in their layout, the copies load as the
originals do (``extends:`` and the drive profiles resolve beside them), an existing file is refused in one line;
``flexrt --version`` names the installed version. The install itself: tests/app/test_install.py."""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
from pathlib import Path

import pytest

from flexrt.config import load_config, to_mapping
from flexrt.config.packaged import PATTERNS, copy_shipped, shipped_dir, shipped_files


def _flexrt(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "flexrt", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_the_shipped_folder_is_the_checkout_s_config(root: Path) -> None:
    assert shipped_dir().resolve() == (root / "config").resolve()
    mine = sorted(p.relative_to(root / "config") for pattern in PATTERNS for p in (root / "config").glob(pattern))
    assert shipped_files() == mine and Path("default.yaml") in mine and Path("drives/maxon-epos4.yaml") in mine


def test_pyproject_ships_what_the_package_looks_for(root: Path) -> None:
    tomllib = pytest.importorskip("tomllib")
    data = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert data["flexrt.config"] == [f"shipped/{p}" for p in PATTERNS]


def test_init_copies_every_config_and_the_copies_load_as_the_originals(tmp_path: Path, root: Path) -> None:
    r = _flexrt("init", "mine", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for f in shipped_files():
        assert (tmp_path / "mine" / f).read_bytes() == (root / "config" / f).read_bytes(), f
    for name in ("default.yaml", "two_encoder.yaml", "two_encoder_2khz.yaml"):
        assert to_mapping(load_config(tmp_path / "mine" / name)) == to_mapping(load_config(root / "config" / name))


def test_init_refuses_to_overwrite_in_one_line_unless_forced(tmp_path: Path) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "default.yaml").write_text("name: mine\n")
    r = _flexrt("init", "mine", cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == [
        "flexrt init: mine/default.yaml: exists already (--force overwrites the shipped configs there)"]
    assert (tmp_path / "mine" / "default.yaml").read_text() == "name: mine\n"
    assert list((tmp_path / "mine").iterdir()) == [tmp_path / "mine" / "default.yaml"]  # nothing else written
    written = copy_shipped(tmp_path / "mine", force=True)
    assert len(written) == len(shipped_files()) and load_config(tmp_path / "mine" / "default.yaml").name != "mine"


def test_init_into_a_file_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("")
    r = _flexrt("init", "afile", cwd=tmp_path)
    assert (r.returncode, r.stderr) == (2, "flexrt init: afile: exists and is not a folder\n")


def test_version_is_the_package_s(tmp_path: Path) -> None:
    r = _flexrt("--version", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout == f"flexrt {importlib.metadata.version('flexrt')}\n"
