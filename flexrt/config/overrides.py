"""Command-line flags that override config keys (``--duration`` -> ``hil.duration``), validated like the file.

:func:`with_flags` sets each given flag's key and validates the result, so that a bad flag is refused in one line
naming the flag, before any run folder exists: ``--duration: must be in (0, 3600] s, got -1.0``. :func:`check_flag`
holds a flag that is no config key to a range written as in :data:`flexrt.config.bounds.BOUNDS`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from flexrt.config.bounds import Range, check_range
from flexrt.config.checks import validate
from flexrt.config.sections import RunConfig
from flexrt.errors import ConfigError


def with_flags(cfg: RunConfig, flags: dict[str, tuple[str, Any]]) -> RunConfig:
    """``cfg`` with each ``"section.key": (flag, value)`` applied (value None: the flag was not given), validated;
    an error about an overridden key names the flag instead."""
    given = {key: (flag, value) for key, (flag, value) in flags.items() if value is not None}
    for key, (_, value) in given.items():
        cfg = _replace(cfg, key.split("."), value)
    try:
        return validate(cfg)
    except ConfigError as e:
        text = str(e)
        for key, (flag, _) in given.items():
            if text.startswith(f"{key}:"):
                raise ConfigError(flag + text[len(key):]) from None
        raise


def check_flag(value: Any, spec: str, flag: str) -> Any:
    """``value`` if finite and within ``spec`` (``"[0, 0.9)"``, ``"[1, 100000] plants"``); else ConfigError
    ``flag: must be in ...``. None (the flag not given) passes."""
    if value is not None:
        check_range(value, Range.parse(spec), flag)
    return value


def _replace(obj: Any, keys: list[str], value: Any) -> Any:
    if len(keys) == 1:
        return dataclasses.replace(obj, **{keys[0]: value})
    return dataclasses.replace(obj, **{keys[0]: _replace(getattr(obj, keys[0]), keys[1:], value)})
