"""Two workers, two real processes, one study: in the default journal file, in SQLite, and ``--workers 2``.

Each worker runs the same command with the same ``--study`` and ``--storage``, as on two machines. The study ends
with the sum of both workers' trials (each trial records the worker that ran it), numbered without a gap or a
duplicate, at the total asked (one more when both workers start the last trial at the same moment)."""

from __future__ import annotations

import json
import subprocess
from collections import Counter
from pathlib import Path

import pytest

from tests.tune.conftest import trials_of, tune_cmd

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

STUDY = "shared"
TARGET = 8


def two_workers(config: Path, storage: str, tmp_path: Path) -> None:
    """Start two ``flexrt tune`` processes on one study; assert what the module docstring says."""
    procs = [subprocess.Popen(tune_cmd(config, "--trials", str(TARGET), "--out", str(tmp_path / f"w{i}"), "--study",
                                       STUDY, "--storage", storage, "--seed", str(i)),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in (1, 2)]
    ran = []
    for p in procs:
        out, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
        ran.append(json.loads((Path(p.args[p.args.index("--out") + 1]) / "study.json").read_text())["ran_now"][0])
    trials = trials_of(storage, STUDY)
    numbers = sorted(t.number for t in trials)
    assert numbers == list(range(len(trials)))
    assert all(t.state.name == "COMPLETE" for t in trials)
    assert TARGET <= len(trials) <= TARGET + 1 and sum(ran) == len(trials)
    by_worker = Counter(t.user_attrs["worker"] for t in trials)
    assert sorted(by_worker.values()) == sorted(ran) and len(by_worker) == 2  # both took part


def test_two_processes_share_a_journal_file(tiny_config: Path, tmp_path: Path) -> None:
    two_workers(tiny_config, str(tmp_path / "shared.log"), tmp_path)


def test_two_processes_share_sqlite(tiny_config: Path, tmp_path: Path) -> None:
    two_workers(tiny_config, f"sqlite:///{tmp_path / 'shared.db'}", tmp_path)


@pytest.mark.parametrize("workers", [2])
def test_local_workers_share_the_default_storage(tiny_config: Path, tmp_path: Path, workers: int) -> None:
    out = tmp_path / "out"
    r = subprocess.run(tune_cmd(tiny_config, "--trials", str(TARGET), "--out", str(out), "--workers", str(workers)),
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "study.json").read_text())
    assert len(summary["ran_now"]) == workers and sum(summary["ran_now"]) == summary["trials"]["complete"]
    assert TARGET <= summary["trials"]["complete"] <= TARGET + workers - 1
    assert len({t.user_attrs["worker"] for t in trials_of(str(out / "study.log"), "default-design_a")}) == workers
