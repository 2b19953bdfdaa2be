"""Reading one YAML file (a config or a drive profile) into plain data, every failure a one-line ConfigError.

The file must be at most :data:`MAX_BYTES` long and UTF-8 text; YAML errors give their line. It is parsed by
libyaml where PyYAML has it (``CSafeLoader``: the same safe types, ~7x faster, so that even the largest file
allowed parses in well under a second; it refuses nesting beyond ~1000 levels) and by the pure-Python
``SafeLoader`` otherwise, whose recursion limit then gives the same message. Aliases are not expanded here: PyYAML
builds an aliased node once and shares it, and the free-form fields that could hold such a structure are measured
later with a budget (:mod:`flexrt.config.freeform`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from flexrt.errors import ConfigError

MAX_BYTES = 256 << 10  # a config is a few kB; this is 60 times config/default.yaml
LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_yaml(path: Path, key: str, name: str = "") -> Any:
    """The document of ``path``. Errors start with ``key`` (the path as the user gave it, or the config key that
    names the file, then the file's ``name``): ``drive.profile: cannot read p.yaml (No such file or directory)``."""
    n = f" {name}" if name else ""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_BYTES + 1)
    except OSError as e:
        raise ConfigError(f"{key}: cannot read{n} ({e.strerror or type(e).__name__})") from None
    except ValueError as e:  # a NUL in the path
        raise ConfigError(f"{key}: cannot read{n} ({e})") from None
    if len(raw) > MAX_BYTES:
        raise ConfigError(f"{key}:{n} too large (more than {MAX_BYTES >> 10} KiB): not a config file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise ConfigError(f"{key}:{n} line {line}: not UTF-8 text (byte 0x{raw[e.start]:02X} at offset {e.start})"
                          ) from None
    try:
        return yaml.load(text, Loader=LOADER)  # a safe loader: plain data only
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{key}:{n}{where} invalid YAML ({getattr(e, 'problem', None) or e})") from None
    except RecursionError:
        raise ConfigError(f"{key}:{n} invalid YAML (exceeded maximum nesting depth)") from None
