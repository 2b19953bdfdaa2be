"""A tiny tuning problem: design A's plant and timing, 0.15 s per trial (17 plants), so that a study of a few
trials runs in seconds; and helpers that run ``flexrt tune`` as a real process."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

# the study's mechanics start from design A, which misses every one of tune's default margins (R1-R5): off here
# (tests/tune/test_margins.py tunes with them on)
NO_MARGINS = {"gain_nominal": None, "gain_corners": None, "delay_periods": None, "min_damping": None,
              "wide_spread": None, "drive_train": None}
TINY = {"duration": 0.15, "metrics": {"window": [0.05, 0.15]},
        "tune": {"controller": "design_a", "seed": 7, "structure": False}, "margins": NO_MARGINS}


@pytest.fixture
def tiny_config(root: Path, tmp_path: Path) -> Path:
    """config/default.yaml cut to 0.15 s, tuning design_a (gains only)."""
    data: dict[str, Any] = yaml.safe_load((root / "config" / "default.yaml").read_text())
    data.update(TINY)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def tune_cmd(config: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "flexrt", "tune", str(config), "--quiet", *args]


def run_tune(config: Path, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``flexrt tune CONFIG --quiet ARGS`` in a process of its own."""
    return subprocess.run(tune_cmd(config, *args), capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})


def tune_here(config: Path, *args: str) -> tuple[int, str, str]:
    """``flexrt tune CONFIG --quiet ARGS`` in this process (the same code as the command, without a process's
    start-up time): (exit code, stdout, stderr)."""
    from flexrt.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["tune", str(config), "--quiet", *args])
    return code, out.getvalue(), err.getvalue()


def trials_of(storage: str, study: str) -> list[Any]:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    from flexrt.tune.storage import open_storage

    return optuna.load_study(study_name=study, storage=open_storage(storage)).get_trials()
