"""A tracing backend of :mod:`flexrt.ops`: run the one implementation once on symbols, get straight-line source.

Every model, observer and law is written against an ``ops`` namespace with only ``+ - * /``, comparisons and the
elementwise functions of :mod:`flexrt.ops`. Run on :class:`Sym` values with
:data:`~flexrt.sim.trace_ops.TRACE`, that same code records each operation, in its order and with its operands,
as one line of Python source; the source is then compiled
(:mod:`flexrt.sim.compiled` hands it to numba). Nothing is re-derived by hand, so the compiled code is the scalar
code's arithmetic, operation for operation, and gives its bits (IEEE ``+ - * /`` are correctly rounded in both;
``sin``/``cos``/``tanh``/``exp`` are the C library's in both; no reassociation or fused multiply-add is allowed).

Three kinds of value meet in a trace:

- symbols of the state, the plant parameters and the like (inputs, or results of operations on them);
- the sample index ``k`` and what is computed from it alone ("k-only": t = k T, the times of the RK4 stages);
  their Python expression in ``k`` is kept, so that a time-only function (a reference, a disturbance: plain
  Python with its own branches) is evaluated in Python over all k beforehand and read from a table
  (:meth:`Program.time_function`), and a branch on a k-only value (the enable ramp's ``k r < 1``) is taken at the
  trace's ``k`` and recorded as a guard: the trace is valid for the samples whose guards agree;
- Python numbers (config values, gains): lifted into the constant vector ``c`` (deduplicated by their bits), so
  that a controller with other gains reuses the same compiled code.

A branch on a symbol's value raises :class:`NotTraceable` (such code cannot be compiled this way). Identical
operations on identical operands are emitted once (common subexpressions: pure functions, same bits).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import numpy as np


class NotTraceable(TypeError):
    """The traced code branched on a symbol's value, or used an operation the tracer does not know."""


class TraceTooLong(RuntimeError):
    """The trace passed its line budget (``Trace.max_lines``): too long to be worth compiling."""


Operand = Any  # a Sym or a Python number


class Program:
    """What the traces of one compiled kernel share: constants, time tables and the variants' source."""

    def __init__(self) -> None:
        self.consts: list[float] = []
        self._const_ix: dict[bytes, int] = {}
        self.tables: list[tuple[Callable[[Any], Any], str, int, int]] = []  # (fn, k-expression, n out, first col)
        self._table_ix: dict[tuple[int, str], tuple[Sym, ...]] = {}
        self._fn_keep: list[Any] = []  # keeps the functions of the tables alive (their id is part of the key)
        self.n_cols = 0

    def const(self, v: float) -> str:
        key = struct.pack("<d", float(v))
        j = self._const_ix.get(key)
        if j is None:
            j = self._const_ix[key] = len(self.consts)
            self.consts.append(float(v))
        return f"c[{j}]"

    def table_values(self, n: int, cache: dict[Any, np.ndarray] | None = None) -> np.ndarray:
        """(n, columns) values of the time tables for samples k = 0 .. n-1, evaluated in Python by the functions
        themselves at the times the traced code computes (its k-expressions, evaluated with k a Python int)."""
        out = np.zeros((n, max(1, self.n_cols)))
        for fn, kexpr, nout, col in self.tables:
            key = None
            try:
                key = (fn, kexpr, n)
                hit = cache.get(key) if cache is not None else None
            except TypeError:  # an unhashable function: no caching
                key, hit = None, None
            if hit is None:
                times = eval(f"lambda k: {kexpr}", {"math": math, "np": np})  # noqa: S307 - generated from the trace
                hit = np.array([fn(times(k)) for k in range(n)], dtype=float).reshape(n, nout)
                if cache is not None and key is not None:
                    cache[key] = hit
            out[:, col:col + nout] = hit
        return out

    def time_function(self, fn: Callable[[Any], Any], nout: int) -> Callable[[Any], Any]:
        """Wrap a function of time alone (returning ``nout`` floats, a tuple when ``nout`` > 1): called with a
        k-only symbol it returns symbols read from the time table; called with a number it is ``fn`` itself."""

        def wrapped(t: Any) -> Any:
            if not isinstance(t, Sym):
                return fn(t)
            if t.kexpr is None:
                raise NotTraceable("a time function called with a value that is not a function of k alone")
            key = (id(fn), t.kexpr)
            syms = self._table_ix.get(key)
            if syms is None:
                col = self.n_cols
                self.n_cols += nout
                self.tables.append((fn, t.kexpr, nout, col))
                self._fn_keep.append(fn)
                syms = tuple(t.trace.load(f"tab[k, {col + j}]") for j in range(nout))
                self._table_ix[key] = syms
            else:
                syms = tuple(t.trace.load_again(s) for s in syms)
            return syms if nout > 1 else syms[0]

        return wrapped


class Trace:
    """One traced function: its lines, in order, and the guards its k-only branches took."""

    def __init__(self, program: Program, k: int):
        self.program = program
        self.k = k  # the sample the trace is taken at (k-only branches are decided there)
        self.lines: list[str] = []
        self.guards: list[tuple[str, bool]] = []
        self._memo: dict[tuple[Any, ...], Sym] = {}
        self._n = 0
        self._loaded: dict[str, Sym] = {}
        self.max_lines: int | None = None

    def _new(self, expr: str, kexpr: str | None = None) -> Sym:
        if self.max_lines is not None and self._n >= self.max_lines:
            raise TraceTooLong(f"more than {self.max_lines} lines")
        name = f"v{self._n}"
        self._n += 1
        self.lines.append(f"{name} = {expr}")
        return Sym(self, name, kexpr)

    def load(self, source: str) -> Sym:
        """A symbol bound to ``source`` (an input: ``z[3]``, ``P[0]``, ``tab[k, 2]``)."""
        s = self._loaded.get(source)
        if s is None:
            s = self._loaded[source] = self._new(source)
        return s

    def load_again(self, s: Sym) -> Sym:
        return s if s.trace is self else self.load(s.source_of_load())

    def index(self) -> Sym:
        """The sample index k (an int in the compiled code)."""
        return Sym(self, "k", "k")

    def operand(self, v: Operand) -> str:
        if isinstance(v, Sym):
            if v.trace is not self:
                raise NotTraceable("a symbol of another trace")
            return v.name
        if isinstance(v, bool | np.bool_):
            return "True" if v else "False"
        if isinstance(v, int | float | np.floating | np.integer):
            return self.program.const(float(v))
        raise NotTraceable(f"operand of type {type(v).__name__}")

    def op(self, template: str, *args: Operand, kind: str = "f") -> Sym:
        """Emit ``template`` (``{0}``, ``{1}`` .. the operands) once per distinct operand list."""
        ks = [a.kexpr if isinstance(a, Sym) else (repr(a) if isinstance(a, int | float) else None) for a in args]
        if all(k is not None for k in ks) and any(isinstance(a, Sym) for a in args):
            kexpr = "(" + template.format(*ks) + ")"  # k-only: kept as an expression in k, literals inline
            return self._memo_get(("k", kexpr), lambda: self._new(kexpr, kexpr))
        names = [self.operand(a) for a in args]
        expr = template.format(*names)
        return self._memo_get((kind, expr), lambda: self._new(expr))

    def _memo_get(self, key: tuple[Any, ...], make: Callable[[], Sym]) -> Sym:
        s = self._memo.get(key)
        if s is None:
            s = self._memo[key] = make()
        return s

    def guard(self, kexpr: str) -> bool:
        """Decide a k-only condition at this trace's k and remember it."""
        result = bool(eval(kexpr, {"math": math, "np": np}, {"k": self.k}))  # noqa: S307 - generated from the trace
        self.guards.append((kexpr, result))
        return result


class Sym:
    """A traced scalar (float, or bool for comparisons); arithmetic on it records source lines."""

    __slots__ = ("trace", "name", "kexpr")

    def __init__(self, trace: Trace, name: str, kexpr: str | None = None):
        self.trace = trace
        self.name = name
        self.kexpr = kexpr

    def source_of_load(self) -> str:
        for src, s in self.trace._loaded.items():
            if s is self:
                return src
        raise NotTraceable("not an input")

    def _bin(self, other: Operand, template: str) -> Sym:
        return self.trace.op(template, self, other)

    def _rbin(self, other: Operand, template: str) -> Sym:
        return self.trace.op(template, other, self)

    def __add__(self, o: Operand) -> Sym:
        return self._bin(o, "{0} + {1}")

    def __radd__(self, o: Operand) -> Sym:
        return self._rbin(o, "{0} + {1}")

    def __sub__(self, o: Operand) -> Sym:
        return self._bin(o, "{0} - {1}")

    def __rsub__(self, o: Operand) -> Sym:
        return self._rbin(o, "{0} - {1}")

    def __mul__(self, o: Operand) -> Sym:
        return self._bin(o, "{0} * {1}")

    def __rmul__(self, o: Operand) -> Sym:
        return self._rbin(o, "{0} * {1}")

    def __truediv__(self, o: Operand) -> Sym:
        return self._bin(o, "{0} / {1}")

    def __rtruediv__(self, o: Operand) -> Sym:
        return self._rbin(o, "{0} / {1}")

    def __neg__(self) -> Sym:
        return self.trace.op("-{0}", self)

    def __abs__(self) -> Sym:
        return self.trace.op("abs({0})", self)

    def _cmp(self, o: Operand, sym: str) -> Any:
        r = self.trace.op("{0} " + sym + " {1}", self, o, kind="b")
        return self.trace.guard(r.kexpr) if r.kexpr is not None else r

    def __lt__(self, o: Operand) -> Any:
        return self._cmp(o, "<")

    def __le__(self, o: Operand) -> Any:
        return self._cmp(o, "<=")

    def __gt__(self, o: Operand) -> Any:
        return self._cmp(o, ">")

    def __ge__(self, o: Operand) -> Any:
        return self._cmp(o, ">=")

    def __or__(self, o: Operand) -> Sym:
        return self.trace.op("({0} or {1})", self, o, kind="b")

    def __ror__(self, o: Operand) -> Sym:
        return self.trace.op("({0} or {1})", o, self, kind="b")

    def __invert__(self) -> Sym:
        return self.trace.op("(not {0})", self, kind="b")

    def __bool__(self) -> bool:
        raise NotTraceable(f"a branch on the value of {self.name}")

    def __eq__(self, o: object) -> bool:  # type: ignore[override]
        raise NotTraceable(f"an equality test on the value of {self.name}")

    def __ne__(self, o: object) -> bool:  # type: ignore[override]
        raise NotTraceable(f"an equality test on the value of {self.name}")

    __hash__ = None  # type: ignore[assignment]  # == is not defined on symbols
