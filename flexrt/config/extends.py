"""``extends:``: a run configuration written as its differences from another one.

``extends: default.yaml`` names a config in the same folder. The base file is read (it may extend another in
turn), and this file's keys are laid over it: a mapping merges key by key, at any depth (``controllers``
gains a controller, ``drive: {pdo_layout: compact_dual}`` changes one key and keeps the rest); any other value
(a number, a list, null) replaces the base's. Nothing can be removed. The base must lie in the same folder,
so that relative paths in either file (``drive.eds``, ``drive.profile``, ``tune.compare``) mean the same
file. Errors are one line naming the key: ``extends: cannot read defualt.yaml (No such file or directory)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flexrt.config.renamed import renamed
from flexrt.config.yamlfile import read_yaml
from flexrt.errors import ConfigError

MAX_DEPTH = 8  # files in one chain of extends


def with_base(data: Any, path: Path) -> Any:
    """``data`` (the document of ``path``) laid over the chain of configs it extends; ``data`` unchanged when it
    has no ``extends``."""
    seen = [path.resolve()]
    while isinstance(data, dict) and "extends" in data:
        name = data["extends"]
        if not isinstance(name, str) or not name:
            raise ConfigError(f"extends: expected a config file name, got {name!r}")
        base = (seen[-1].parent / name).resolve()
        if base.parent != seen[0].parent:
            raise ConfigError(f"extends: {name} must be a config in the same folder as {seen[0].name} "
                              "(relative paths in both then name the same files)")
        if base in seen:
            raise ConfigError(f"extends: {name} extends itself (" + " -> ".join(p.name for p in [*seen, base])
                              + ")")
        if len(seen) > MAX_DEPTH:
            raise ConfigError(f"extends: more than {MAX_DEPTH} files in one chain")
        parent = renamed(read_yaml(base, "extends", name), name)
        if not isinstance(parent, dict):
            raise ConfigError(f"extends: {name} is not a mapping of config sections")
        seen.append(base)
        data = merged(parent, {k: v for k, v in data.items() if k != "extends"})
    return data


def merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` laid over ``base``: mappings merge key by key, at any depth; any other value replaces."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
