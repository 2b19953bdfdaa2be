"""The three second-order command filters and compensating signals xi (eq. 21-22, 24-25, 27-28).

Consistent filter form (the paper's eq. 21 mixes two): for each stage i

    z1' = z2,  z2' = -2 zeta wn z2 - wn^2 (z1 - beta_i)      -> beta_i^c = z1, beta_i^c' = z2

and the compensating signals

    xi1' = -k1 xi1 + (b1c - b1) + xi2
    xi2' = -k2 xi2 + a23 (b2c - b2) + a23 xi3
    xi3' = -k3 xi3 + (b3c - b3)

are one 9-state linear system driven by the betas held over a sample, discretised by exact ZOH
(wn T = 0.8 at 1 kHz: forward Euler would be wrong).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexrt.control.linear import compile_affine, zoh

# state order: b11c, b12c, b21c, b22c, b31c, b32c, xi1, xi2, xi3


def filter_system(k: tuple[float, ...], a23: float, wn: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of the 9-state filter + xi system with inputs (beta1, beta2, beta3)."""
    A = np.zeros((9, 9))
    B = np.zeros((9, 3))
    for i in range(3):
        A[2 * i, 2 * i + 1] = 1.0
        A[2 * i + 1, 2 * i] = -wn * wn
        A[2 * i + 1, 2 * i + 1] = -2.0 * zeta * wn
        B[2 * i + 1, i] = wn * wn
    k1, k2, k3 = k[0], k[1], k[2]
    A[6, 6], A[6, 0], A[6, 7], B[6, 0] = -k1, 1.0, 1.0, -1.0
    A[7, 7], A[7, 2], A[7, 8], B[7, 1] = -k2, a23, a23, -a23
    A[8, 8], A[8, 4], B[8, 2] = -k3, 1.0, -1.0
    return A, B


class CommandFilters:
    """Holds the 9 filter/xi states ``s`` (order above); :meth:`advance` steps them one period T [s] with the betas
    held. ``reset`` zeroes them; callers may write ``s`` directly (the laws' initialisation)."""

    def __init__(self, k: tuple[float, ...], a23: float, wn: float, zeta: float, T: float):
        Ad, Bd = zoh(*filter_system(k, a23, wn, zeta), T)
        self._step = compile_affine(Ad, Bd)
        self.s: list[Any] = [0.0] * 9

    def reset(self) -> None:
        self.s = [0.0] * 9

    def advance(self, b1: Any, b2: Any, b3: Any) -> None:
        self.s = list(self._step(*self.s, b1, b2, b3))
