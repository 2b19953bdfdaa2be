"""Exact zero-order-hold discretisation and compiled affine maps for the hot path."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg import expm


def zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gam) with Phi = expm(A T), Gam = int_0^T expm(A s) ds B: exact for inputs held over T [s].

    A is (n, n), B is (n, m); x_{k+1} = Phi x_k + Gam u_k for u held over [t_k, t_k + T).
    """
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    e = expm(aug * T)
    return e[:n, :n], e[:n, n:]


def compile_affine(M: np.ndarray, N: np.ndarray | None = None) -> Callable[..., tuple[Any, ...]]:
    """Compile ``(x..., u...) -> M x + N u`` into one unrolled Python function (exact zeros skipped).

    The result takes the entries of x then u as positional arguments and returns a tuple of ``n_out`` values. It
    works on floats and, unchanged, on numpy arrays (one entry per sample): the control cycle does no
    matrix-library call, allocation or loop for these small fixed maps. The coefficients are the matrices' exact
    float values (``repr``), summed in column order, exact zeros skipped.
    """
    M = np.atleast_2d(np.asarray(M, dtype=float))
    n_out, n_x = M.shape
    N = np.zeros((n_out, 0)) if N is None else np.atleast_2d(np.asarray(N, dtype=float))
    n_u = N.shape[1]
    xs = [f"x{j}" for j in range(n_x)]
    us = [f"u{j}" for j in range(n_u)]
    rows = []
    for i in range(n_out):
        terms = [f"{float(M[i, j])!r}*{xs[j]}" for j in range(n_x) if M[i, j] != 0.0]
        terms += [f"{float(N[i, j])!r}*{us[j]}" for j in range(n_u) if N[i, j] != 0.0]
        rows.append(" + ".join(terms) if terms else "0.0*" + (xs + us)[0])
    src = f"def _affine({', '.join(xs + us)}):\n    return ({', '.join(rows)},)\n"
    namespace: dict[str, Any] = {}
    exec(compile(src, "<compiled affine map>", "exec"), namespace)  # noqa: S102 - generated from float matrices
    fn = namespace["_affine"]
    fn.__doc__ = f"Compiled affine map: {n_out} outputs from {n_x} states and {n_u} inputs."
    return fn
