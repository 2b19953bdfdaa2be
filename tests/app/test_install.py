"""``pip install .`` (not editable) into a fresh virtualenv gives working ``flexrt`` and ``flexrt-emulator``
commands that find their own data (the emulator's EDS, the shipped configs) without the source tree: from an empty
folder, with no source on ``sys.path``, ``flexrt init`` copies the configs and the default bench runs and completes.

The real-time tier: a real install and a real bench on the wall clock. The dependencies come from this test's own
environment (a ``.pth`` file naming its site-packages, so that nothing is downloaded but the build backend that
``pip install .`` asks for); flexrt itself is built from a copy of the checkout's files and installed as a wheel.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import tarfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime


def _copy_checkout(root: Path, dest: Path) -> None:
    """The checkout's files as git knows them (tracked, and new ones not ignored), links kept."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=root, check=True,
                           capture_output=True).stdout.decode().split("\0")
    archive = dest.parent / "src.tar"
    with tarfile.open(archive, "w") as tar:
        for f in files:
            if f and ((root / f).exists() or (root / f).is_symlink()):
                tar.add(root / f, arcname=f, recursive=False)
    with tarfile.open(archive) as tar:
        tar.extractall(dest, filter="tar")


def test_a_wheel_install_runs_the_default_bench_from_an_empty_folder(tmp_path: Path, root: Path) -> None:
    src, venv, work = tmp_path / "src", tmp_path / "venv", tmp_path / "empty"
    work.mkdir()
    _copy_checkout(root, src)
    subprocess.run([sys._base_executable, "-m", "venv", str(venv)], check=True, timeout=300)  # type: ignore[attr-defined]
    py = venv / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    (Path(purelib) / "flexrt-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(PYTHONSAFEPATH="1", OPENBLAS_NUM_THREADS="1", PIP_DISABLE_PIP_VERSION_CHECK="1")
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(src)], cwd=work, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr

    def run(*cmd: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        return subprocess.run(list(cmd), cwd=work, env=env, capture_output=True, text=True, timeout=timeout)

    where = run(str(py), "-c", "import json, sys, flexrt, emulator, emulator.od as od; print(json.dumps("
                "[flexrt.__file__, emulator.__file__, str(od.EDS_PATH), od.EDS_PATH.is_file(), sys.path]))")
    assert where.returncode == 0, where.stderr
    flexrt_file, emulator_file, eds, eds_found, path = json.loads(where.stdout)
    assert Path(flexrt_file).is_relative_to(purelib) and Path(emulator_file).is_relative_to(purelib)
    assert Path(eds).is_relative_to(purelib) and eds_found
    assert not any(Path(p).resolve() in (root.resolve(), src.resolve()) for p in path if p), path

    version = run(str(venv / "bin" / "flexrt"), "--version")
    assert version.returncode == 0 and version.stdout.startswith("flexrt ") and "unknown" not in version.stdout
    emu = run(str(venv / "bin" / "flexrt-emulator"), "--help")
    assert emu.returncode == 0 and "--eds" in emu.stdout, emu.stderr

    init = run(str(venv / "bin" / "flexrt"), "init", "cfg")
    assert init.returncode == 0, init.stderr
    assert {"default.yaml", "two_encoder.yaml", "drives"} <= {p.name for p in (work / "cfg").iterdir()}
    bench = run(str(venv / "bin" / "flexrt"), "hil", "cfg/default.yaml", "--duration", "1", "--out", "run",
                timeout=300)
    assert bench.returncode == 0, bench.stdout[-3000:] + bench.stderr[-3000:]
    assert "exit codes controller 0, emulator 0" in bench.stdout + bench.stderr
    metrics = json.loads((work / "run" / "metrics.json").read_text())
    assert "comparison" in metrics  # the bench against the offline simulation: the run folder is complete
    assert (work / "run" / "records.npz").is_file() and (work / "run" / "plant.npz").is_file()
