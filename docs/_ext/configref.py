"""Every config key, read from the code: the dataclasses under :class:`flexrt.config.sections.RunConfig`, their
``#:`` doc comments (read by :class:`sphinx.pycode.ModuleAnalyzer`, as autodoc reads them) and the bounds table
(:data:`flexrt.config.bounds.BOUNDS`). The docs' config reference is rendered from :func:`config_keys`; the tests
use :func:`missing_descriptions`."""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from dataclasses import dataclass
from functools import cache
from typing import Any

from sphinx.pycode import ModuleAnalyzer

from flexrt.config.bounds import BOUNDS
from flexrt.config.objects import ObjectRef
from flexrt.config.sections import RunConfig

LEAVES = (ObjectRef,)  # dataclasses written as one YAML value ("0x60E4:1")
_UNIT = re.compile(r"^\[([^\]]+)\]\s*")


@dataclass(frozen=True)
class Key:
    """One config key: its dotted path (``*`` a name under a mapping, ``[*]`` a list index), where it is declared,
    its type, default, description, unit and range."""

    path: str
    owner: type
    field: str
    type: str
    default: str
    description: str
    unit: str
    bound: str

    @property
    def section(self) -> str:
        head = self.path.split(".", 1)[0]
        return head if "." in self.path else "(top level)"


@cache
def _attr_docs(module: str) -> dict[tuple[str, str], list[str]]:
    analyzer = ModuleAnalyzer.for_module(module)
    return analyzer.find_attr_docs()


def description(cls: type, name: str) -> str:
    """The ``#:`` doc comment of field ``name`` of dataclass ``cls`` (empty when there is none)."""
    lines = _attr_docs(cls.__module__).get((cls.__qualname__, name), [])
    return " ".join(line.strip() for line in lines if line.strip())


def _type_text(tp: Any) -> str:
    if tp is type(None):
        return "null"
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Literal:
        return " | ".join(repr(a) if not isinstance(a, str) else a for a in args)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(_type_text(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_text(args[0])}"
        return "[" + ", ".join(_type_text(a) for a in args) + "]"
    if origin is dict:
        return f"mapping of {_type_text(args[1])}"
    if tp is ObjectRef:
        return "object (0xIIII:S)"
    if dataclasses.is_dataclass(tp):
        return "section"
    return getattr(tp, "__name__", str(tp))


def _default_text(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    if dataclasses.is_dataclass(value) and not isinstance(value, LEAVES):
        return "(section)"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, ObjectRef):
        return str(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_default_text_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_default_text_value(v)}" for k, v in value.items()) + "}" if value else "{}"
    return _default_text_value(value)


def _default_text_value(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(_default_text_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, ObjectRef):
        return str(v)
    if v is None:
        return "null"
    return str(v)


def _sections(tp: Any, path: str) -> list[tuple[type, str]]:
    """The dataclasses (with their key path) that a field of type ``tp`` at ``path`` holds."""
    if dataclasses.is_dataclass(tp) and not (isinstance(tp, type) and issubclass(tp, LEAVES)):
        return [(tp, path)]
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    out: list[tuple[type, str]] = []
    if origin in (typing.Union, types.UnionType):
        for a in args:
            out += _sections(a, path)
    elif origin is tuple:
        for a in ({args[0]} if len(args) == 2 and args[1] is Ellipsis else set(args)):
            out += _sections(a, f"{path}[*]")
    elif origin is dict:
        out += _sections(args[1], f"{path}.*")
    return out


def _bound(path: str) -> str:
    for p in (path, f"{path}[*]", f"{path}[*][*]", f"{path}.*"):
        if p in BOUNDS:
            return BOUNDS[p]
    return ""


def config_keys(root: type = RunConfig, prefix: str = "") -> list[Key]:
    """Every key under ``root``, depth first in declaration order; a nested section is a key too."""
    keys: list[Key] = []
    hints = typing.get_type_hints(root)
    for f in dataclasses.fields(root):
        path = f"{prefix}{f.name}"
        text = description(root, f.name)
        m = _UNIT.match(text)
        bound = _bound(path)
        unit = m.group(1) if m else (bound.split(maxsplit=2)[2] if len(bound.split(maxsplit=2)) > 2 else "")
        keys.append(Key(path, root, f.name, _type_text(hints[f.name]), _default_text(f), text, unit, bound))
        seen: set[type] = set()
        for cls, sub in _sections(hints[f.name], path):
            if cls not in seen:
                seen.add(cls)
                keys += config_keys(cls, f"{sub}.")
    return keys


def missing_descriptions() -> list[str]:
    """Every key without a description, as ``path (module.Class.field)``."""
    return [f"{k.path} ({k.owner.__module__}.{k.owner.__qualname__}.{k.field})" for k in config_keys()
            if not k.description]
