"""The true plant an identification ran on, and the relative errors of its values against it."""

from __future__ import annotations

from flexrt.config import RunConfig
from flexrt.model.build import true_params


def truth(cfg: RunConfig) -> dict[str, float]:
    p = true_params(cfg)
    return {"I": p.I, "J": p.J, "K": p.K, "MgL": p.mgl, "a1": p.a1, "a2": p.a2}


def errors(summary: dict, cfg: RunConfig) -> dict[str, float]:
    t = truth(cfg)
    return {k: p["value"] / t[k] - 1.0 for k, p in summary["parameters"].items()}
