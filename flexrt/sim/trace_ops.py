"""The tracing backend of :mod:`flexrt.ops` (:data:`TRACE`): the elementwise functions on symbols record a line.

On plain Python numbers they are the scalar backend's functions (a trace may meet constants).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from flexrt.sim.tracing import Operand, Sym


def _fn(name: str, template: str) -> Callable[..., Any]:
    def f(*args: Operand) -> Any:
        if not any(isinstance(a, Sym) for a in args):
            return getattr(_PY, name)(*args)
        tr = next(a.trace for a in args if isinstance(a, Sym))
        return tr.op(template, *args, kind="b" if name == "isfinite" else "f")

    f.__name__ = name
    return f


class _PyScalar:
    """What the traced functions do on plain Python numbers (the scalar backend's definitions)."""

    from flexrt.ops import ScalarOps as _S

    sin = _S.sin
    cos = _S.cos
    tanh = _S.tanh
    exp = _S.exp
    sign = _S.sign
    clip = _S.clip
    rint = _S.rint
    absmax = _S.absmax

    @staticmethod
    def isfinite(x: float) -> Any:
        return np.bool_(math.isfinite(x))  # so that the array-style ``~`` of a caller is a logical not

    @staticmethod
    def floor(x: float) -> float:
        return float(math.floor(x))


_PY = _PyScalar()


class TraceOps:
    """The :mod:`flexrt.ops` backend that records. The emitted forms are the scalar backend's definitions (sign of
    0 and of NaN is 0; clip passes NaN through; rint is half to even; floor gives the float of the integer),
    written for numba (``math`` and ``np`` are in scope of the generated module)."""

    sin = staticmethod(_fn("sin", "math.sin({0})"))
    cos = staticmethod(_fn("cos", "math.cos({0})"))
    tanh = staticmethod(_fn("tanh", "math.tanh({0})"))
    exp = staticmethod(_fn("exp", "math.exp({0})"))
    floor = staticmethod(_fn("floor", "np.floor({0})"))
    sign = staticmethod(_fn("sign", "(1.0 if {0} > 0.0 else (-1.0 if {0} < 0.0 else 0.0))"))
    clip = staticmethod(_fn("clip", "({1} if {0} < {1} else ({2} if {0} > {2} else {0}))"))
    rint = staticmethod(_fn("rint", "np.rint({0})"))
    isfinite = staticmethod(_fn("isfinite", "math.isfinite({0})"))
    absmax = staticmethod(_fn("absmax", "abs({0})"))


TRACE = TraceOps()
