"""Every key of the configuration has a description: a Sphinx doc comment on its dataclass field (``#:`` on the
lines directly above it, or a trailing ``#: ...`` on the field's own line), read from the source with ``tokenize``
and ``ast`` as :class:`sphinx.pycode.ModuleAnalyzer` reads it. A key whose range in the bounds table
(:data:`flexrt.config.bounds.BOUNDS`) has a unit starts its description with that unit in square brackets
(``#: [s] ...``). The config reference of the docs is generated from these comments."""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import re
import tokenize
import types
import typing
from pathlib import Path
from typing import Any

import pytest

from flexrt.config.bounds import RANGES
from flexrt.config.sections import RunConfig

DOC = re.compile(r"^#: ?(.*)$")


@functools.cache
def _comments(path: str) -> dict[int, tuple[str, bool]]:
    """line -> (comment text, alone on its line) of every comment of the file."""
    out: dict[int, tuple[str, bool]] = {}
    with open(path, encoding="utf-8") as f:
        for tok in tokenize.generate_tokens(f.readline):
            if tok.type == tokenize.COMMENT:
                out[tok.start[0]] = (tok.string, tok.line[:tok.start[1]].strip() == "")
    return out


@functools.cache
def _fields(cls: type) -> dict[str, tuple[int, int]]:
    """field name -> (first line, last line) of its definition in the class body."""
    path = inspect.getsourcefile(cls)
    assert path is not None
    tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    node = next(n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == cls.__name__)
    return {s.target.id: (s.lineno, s.end_lineno or s.lineno) for s in node.body
            if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)}


def description(cls: type, name: str) -> str | None:
    """The field's doc comment, None if it has none: as Sphinx reads it, the trailing one on the definition's last
    line first, else the ``#:`` lines directly above it, joined."""
    path = inspect.getsourcefile(cls)
    assert path is not None
    comments = _comments(path)
    first, last = _fields(cls)[name]
    trailing = comments.get(last)
    if trailing is not None and not trailing[1] and (m := DOC.match(trailing[0])):
        return m.group(1).strip() or None
    above: list[str] = []
    line = first - 1
    while line in comments and comments[line][1] and (m := DOC.match(comments[line][0])):
        above.insert(0, m.group(1))
        line -= 1
    return " ".join(above).strip() or None


def _dataclasses_in(tp: Any) -> list[tuple[type, str]]:
    """The dataclass types a field's type holds, with the pattern suffix to reach their fields."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return [d for a in args for d in _dataclasses_in(a)]
    if origin is dict:
        return [(c, ".*" + s) for c, s in _dataclasses_in(args[1])]
    if origin is tuple:
        return [(c, "[*]" + s) for a in args if a is not Ellipsis for c, s in _dataclasses_in(a)]
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return [(tp, "")]
    return []


def config_keys() -> list[tuple[str, type, str]]:
    """(dotted pattern, dataclass, field name) of every key reachable from RunConfig."""
    out: list[tuple[str, type, str]] = []

    def walk(cls: type, prefix: str) -> None:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            pattern = f"{prefix}{f.name}"
            out.append((pattern, cls, f.name))
            for sub, suffix in _dataclasses_in(hints[f.name]):
                walk(sub, f"{pattern}{suffix}.")

    walk(RunConfig, "")
    return out


def _unit(pattern: str) -> str | None:
    """The unit the bounds table gives the key (its own line, or its items' ``[*]``), None without one."""
    for key in (pattern, f"{pattern}[*]", f"{pattern}.*", f"{pattern}[*][*]"):
        if key in RANGES:
            return RANGES[key].unit or None
    return None


KEYS = config_keys()


def test_the_walk_reaches_every_family() -> None:
    patterns = {p for p, _, _ in KEYS}
    for key in ("plant.drive_train.frequency", "controllers.*.observer.design.radius",
                "faults.schedule[*].stall.duration", "supervision.max_missed", "realtime.enabled", "tune.controller",
                "margins.delay", "drive.sdo[*].object", "sensing.latch_jitter.kind", "identify.band"):
        assert any(p.startswith(key) for p in patterns), key
    assert len(KEYS) > 200


def test_every_config_key_has_a_description() -> None:
    missing = sorted({f"{cls.__module__}.{cls.__name__}.{name} ({pattern})" for pattern, cls, name in KEYS
                      if description(cls, name) is None})
    assert not missing, "keys without a #: doc comment:\n" + "\n".join(missing)


def test_a_key_with_a_unit_names_it_first() -> None:
    wrong = []
    for pattern, cls, name in KEYS:
        unit, text = _unit(pattern), description(cls, name) or ""
        if unit is not None and not text.startswith(f"[{unit}]"):
            wrong.append(f"{pattern}: the bounds say {unit!r}, the description starts {text[:30]!r}")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize(("source", "found"), [
    ("    #: [s] above\n    x: float = 1.0\n", "[s] above"),
    ("    #: two\n    #: lines\n    x: float = 1.0\n", "two lines"),
    ("    x: float = 1.0  #: [s] trailing\n", "[s] trailing"),
    ("    x: tuple[int, ...] = (\n        1, 2)  #: at the end\n", "at the end"),
    ("    x: float = 1.0  # a plain comment\n", None),
    ("    # a plain comment\n    x: float = 1.0\n", None),
    ("    #: above, then a gap\n\n    x: float = 1.0\n", None),
])
def test_the_reader_finds_what_sphinx_finds(tmp_path: Path, source: str, found: str | None,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "probe_module.py"
    path.write_text("from dataclasses import dataclass\n\n\n@dataclass\nclass Probe:\n" + source)
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    module = importlib.import_module("probe_module")
    try:
        assert description(module.Probe, "x") == found
    finally:
        _comments.cache_clear()
        _fields.cache_clear()
        import sys

        sys.modules.pop("probe_module", None)
