"""Simulations shared by the tests of this folder: each deterministic run is computed once per session."""

from __future__ import annotations

from typing import Any

import pytest

from flexrt.config import RunConfig, from_mapping, load_config
from flexrt.sim.closed_loop import Trace, simulate
from flexrt.sim.metrics import trace_metrics


def section5_config() -> RunConfig:
    """control-design.md section 5: CFB-delta (wn 600) and SMC, ESO 1300 rad/s, ideal sensing, no delay."""
    observer = {"delay_aware": True, "design": {"pattern": "coincident", "radius": 1300.0}}
    return from_mapping({
        "sensing": {"delay_periods": 0, "quantise_link": False, "quantise_torque": False},
        "controllers": {
            "cfb": {"kind": "cfb_delta", "filter": {"wn": 600.0}, "observer": observer},
            "smc": {"kind": "smc_backstepping", "observer": observer},
        },
    })


def _run_all(cfg: RunConfig) -> tuple[dict[str, Trace], dict[str, dict[str, Any]]]:
    traces = {n: simulate(cfg, n) for n in cfg.controllers}
    return traces, {n: trace_metrics(tr, cfg.metrics.window) for n, tr in traces.items()}


@pytest.fixture(scope="session")
def default_cfg(root) -> RunConfig:
    return load_config(root / "config" / "default.yaml")


@pytest.fixture(scope="session")
def default_runs(default_cfg) -> tuple[dict[str, Trace], dict[str, dict[str, Any]]]:
    """(traces, metrics) of every controller of config/default.yaml, what `flexrt sim` computes."""
    return _run_all(default_cfg)


@pytest.fixture(scope="session")
def default_metrics(default_runs) -> dict[str, dict[str, Any]]:
    return default_runs[1]


@pytest.fixture(scope="session")
def paper_cfg(root) -> RunConfig:
    return load_config(root / "config" / "paper.yaml")


@pytest.fixture(scope="session")
def paper_runs(paper_cfg) -> tuple[dict[str, Trace], dict[str, dict[str, Any]]]:
    return _run_all(paper_cfg)


@pytest.fixture(scope="session")
def section5_metrics() -> dict[str, dict[str, Any]]:
    return _run_all(section5_config())[1]
