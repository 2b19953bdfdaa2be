"""Elementwise math backends.

Every model, observer and control law in flexrt is written once, against an ``ops`` namespace.
With :data:`SCALAR` the values are Python floats (the real-time loop); with :data:`ARRAY` they are numpy arrays
holding one value per sample (vectorised across plants); with :data:`flexrt.sim.trace_ops.TRACE` they are
symbols that record each operation (the batch simulation compiles that record). Only ``+ - * /``, comparisons
and the functions below are used, so the same source serves all three.

Contract: every function is elementwise and both backends evaluate the same formulas, so a batch run agrees
with the scalar runs of its plants to rounding: numpy's vectorised ``tanh``/``sin`` may differ from ``math``'s
in the last bit on long arrays (the tests hold a two-plant batch to the bit). ``sign(0)`` is 0; ``rint``
rounds half to even and returns a float; ``isfinite`` returns a bool (scalar) or a bool array, so callers
combine it with ``|``/``~`` only on the array backend; ``absmax`` is the elementwise ``abs``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class ScalarOps:
    """Python-float backend (fast for one sample at a time)."""

    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    tanh = staticmethod(math.tanh)
    exp = staticmethod(math.exp)
    floor = staticmethod(math.floor)

    @staticmethod
    def sign(x: float) -> float:
        return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)

    @staticmethod
    def clip(x: float, lo: float, hi: float) -> float:
        return lo if x < lo else (hi if x > hi else x)

    @staticmethod
    def rint(x: float) -> float:
        return float(round(x))

    @staticmethod
    def isfinite(x: float) -> bool:
        return math.isfinite(x)

    @staticmethod
    def absmax(x: float) -> float:
        return abs(x)


class ArrayOps:
    """numpy backend: each value is an array with one entry per sample."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    tanh = staticmethod(np.tanh)
    exp = staticmethod(np.exp)
    floor = staticmethod(np.floor)
    sign = staticmethod(np.sign)
    clip = staticmethod(np.clip)
    rint = staticmethod(np.rint)
    isfinite = staticmethod(np.isfinite)

    @staticmethod
    def absmax(x: Any) -> Any:
        return np.abs(x)


SCALAR = ScalarOps()
ARRAY = ArrayOps()
Ops = ScalarOps | ArrayOps
