"""Sane bounds of a run (``divergence`` in the config): beyond them, or non-finite, a run has diverged.

One check for both sides: the offline simulation applies it to the true plant and to the controller's
estimates; the real-time loop, which sees only the estimates and its own law output, stops safely on it.
"""

from __future__ import annotations

from typing import Any

from flexrt.config import DivergenceConfig
from flexrt.ops import SCALAR, Ops


def beyond_bounds(x: tuple[Any, ...], u: Any, div: DivergenceConfig, ops: Ops) -> Any:
    """States or estimates (q1, dq1, q2, dq2) [rad, rad/s] beyond max_angle / max_rate, a law output u [N m]
    beyond max_torque, or any of them not finite (per plant for array backends; a symbol when traced)."""
    lim_a, lim_r = div.max_angle, div.max_rate
    bad = (ops.absmax(x[0]) > lim_a) | (ops.absmax(x[2]) > lim_a)
    bad = bad | (ops.absmax(x[1]) > lim_r) | (ops.absmax(x[3]) > lim_r)
    bad = bad | (ops.absmax(u) > div.max_torque)
    for v in (*x, u):
        bad = (bad or not ops.isfinite(v)) if ops is SCALAR else bad | ~ops.isfinite(v)
    return bad
