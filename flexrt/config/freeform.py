"""Bounds of the free-form parts of a config (``bus.options``, the rows of ``observer.gains.mu1``): size, depth, leaves.

A free-form value is a tree of mappings and lists whose leaves are strings, finite numbers, booleans or null. It is
measured as YAML aliases expand it (an alias counts once per use), with a budget, so that measuring a "billion
laughs" document stops after :data:`MAX_VALUES` values instead of expanding it; a recursive alias trips the depth
bound. Anything beyond a bound is a :class:`~flexrt.errors.ConfigError` naming the field.
"""

from __future__ import annotations

import math
from typing import Any

from flexrt.errors import ConfigError

MAX_VALUES = 1000  # values (mappings, lists and leaves) in one free-form field, aliases expanded
MAX_DEPTH = 8  # nesting levels of mappings / lists below the field
MAX_STRING = 4096  # characters in one string leaf
MAX_INT = 2**63 - 1  # |integer leaf|


def check_freeform(value: Any, path: str) -> None:
    """Raise ConfigError (``path: ...``) unless ``value`` is within the bounds above; never expands more than
    :data:`MAX_VALUES` values, whatever aliases the document holds."""
    budget = [MAX_VALUES]
    _walk(value, path, path, 0, budget)


def _walk(value: Any, field: str, path: str, depth: int, budget: list[int]) -> None:
    budget[0] -= 1
    if budget[0] < 0:
        raise ConfigError(f"{field}: too large: more than {MAX_VALUES} values (each use of a YAML alias counts)")
    if isinstance(value, dict | list | tuple):
        if depth >= MAX_DEPTH:
            raise ConfigError(f"{field}: nested more than {MAX_DEPTH} levels deep (at {path})")
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for key, item in items:
            if isinstance(value, dict):
                if not isinstance(key, str | int) or isinstance(key, bool):
                    raise ConfigError(f"{path}: keys must be strings, got {type(key).__name__}")
                sub = f"{path}.{key}"
            else:
                sub = f"{path}[{key}]"
            _walk(item, field, sub, depth + 1, budget)
        return
    if value is None or isinstance(value, bool):
        return
    if isinstance(value, int):
        if abs(value) > MAX_INT:
            raise ConfigError(f"{path}: integer out of range (|x| <= 2^63 - 1)")
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return
    if isinstance(value, str):
        if len(value) > MAX_STRING:
            raise ConfigError(f"{path}: string longer than {MAX_STRING} characters")
        if "\x00" in value:
            raise ConfigError(f"{path}: string contains a NUL character")
        return
    raise ConfigError(f"{path}: expected a string, number, true/false or null, got {type(value).__name__}")
