"""Simulations shared by the tests of this folder: each deterministic run is computed once per session.

The run definitions are the reference figures' own (``benchmarks/reference_figures.py``), so the pinned
figures and the figures the docs quote come from the very same runs.
"""

from __future__ import annotations

from typing import Any

import pytest

from benchmarks.reference_figures import Runs, run_all, section5_config
from flexrt.config import RunConfig, load_config


@pytest.fixture(scope="session")
def default_cfg(root) -> RunConfig:
    return load_config(root / "config" / "default.yaml")


@pytest.fixture(scope="session")
def default_runs(default_cfg) -> Runs:
    """(traces, metrics) of every controller of config/default.yaml: what `flexrt sim` computes."""
    return run_all(default_cfg)


@pytest.fixture(scope="session")
def default_metrics(default_runs) -> dict[str, dict[str, Any]]:
    return default_runs[1]


@pytest.fixture(scope="session")
def paper_cfg(root) -> RunConfig:
    return load_config(root / "config" / "paper.yaml")


@pytest.fixture(scope="session")
def paper_runs(paper_cfg) -> Runs:
    return run_all(paper_cfg)


@pytest.fixture(scope="session")
def section5_metrics() -> dict[str, dict[str, Any]]:
    """control-design.md section 5's case (ideal sensing, no delay, ESO 1300 rad/s)."""
    return run_all(section5_config())[1]
