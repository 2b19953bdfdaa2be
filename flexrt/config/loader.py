"""YAML -> typed sections: coercion by the dataclasses' type hints, with dotted-path errors.

Unknown keys, wrong types and missing required keys raise :class:`~flexrt.errors.ConfigError` whose message starts
with the dotted key path (``plant.stifness: unknown key (did you mean 'stiffness'?)``). Floats accept ints and
numeric strings such as ``1e-3`` (which PyYAML reads as a string) and must be finite; free-form (``Any``) values
are bounded in size and depth (:mod:`flexrt.config.freeform`); every numeric field's range is checked after the
build (:mod:`flexrt.config.bounds`, from :func:`~flexrt.config.checks.validate`).
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from pathlib import Path
from typing import Any, Literal

from flexrt.config.checks import validate
from flexrt.config.extends import with_base
from flexrt.config.freeform import MAX_STRING, check_freeform
from flexrt.config.renamed import renamed
from flexrt.config.sections import ObjectRef, RunConfig
from flexrt.config.yamlfile import read_yaml
from flexrt.errors import ConfigError

MAX_ITEMS = 1024  # entries of one list or mapping of the schema (CPU lists, SDO writes, fault schedules, ...)
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother = 3, 6, 4, 60, 60


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp)).replace("typing.", "")


def _coerce(value: Any, tp: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        check_freeform(value, path)
        return value
    if origin in (dict, tuple) and args[-1 if origin is dict else 0] is Any:  # free-form: bounded as a whole
        if not isinstance(value, dict if origin is dict else list | tuple):
            raise ConfigError(f"{path}: expected a {'mapping' if origin is dict else 'list'}, got "
                              f"{type(value).__name__}")
        check_freeform(value, path)
        return {str(k): v for k, v in value.items()} if origin is dict else tuple(value)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, path)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{path}: expected one of "
                          + ", ".join(_type_name(a) for a in args if a is not type(None)) + f", got {_short(value)}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{path}: must be one of {', '.join(map(repr, args))}, got {_short(value)}")
        return value
    if tp is ObjectRef:
        return _object_ref(value, path)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {type(value).__name__}")
        if len(value) > MAX_ITEMS:
            raise ConfigError(f"{path}: at most {MAX_ITEMS} entries, got {len(value)}")
        _, vt = args
        return {str(k): _coerce(v, vt, f"{path}.{k}") for k, v in value.items()}
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__}")
        if len(value) > MAX_ITEMS:
            raise ConfigError(f"{path}: at most {MAX_ITEMS} entries, got {len(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {_short(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {_short(value)}")
        return value
    if tp is float:
        if isinstance(value, bool):
            raise ConfigError(f"{path}: expected a number, got {_short(value)}")
        try:
            out = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{path}: expected a number, got {_short(value)}") from None
        except OverflowError:
            raise ConfigError(f"{path}: must be finite, got an integer of {len(str(value))} digits") from None
        if not math.isfinite(out):
            raise ConfigError(f"{path}: must be finite, got {_short(value)}")
        return out
    if tp is complex:
        if isinstance(value, list | tuple) and len(value) == 2:
            return complex(_coerce(value[0], float, path), _coerce(value[1], float, path))
        if isinstance(value, str):
            try:
                out_c = complex(value.replace(" ", "").replace("i", "j"))
            except ValueError:
                raise ConfigError(f"{path}: expected a complex number like -400 or '-323.6+235.1j'") from None
            if not (math.isfinite(out_c.real) and math.isfinite(out_c.imag)):
                raise ConfigError(f"{path}: must be finite, got {_short(value)}")
            return out_c
        return complex(_coerce(value, float, path))
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {_short(value)}")
        if len(value) > MAX_STRING or "\x00" in value:
            raise ConfigError(f"{path}: must be at most {MAX_STRING} characters, without NUL")
        return value
    raise ConfigError(f"{path}: unsupported type {tp}")  # pragma: no cover - schema bug


def _short(value: Any) -> str:
    """``repr`` of a user's value, bounded in length and work: a wrong value may be a whole list, or an alias bomb."""
    return _REPR.repr(value)


def _object_ref(value: Any, path: str) -> ObjectRef:
    """``"0x60E4:1"``, ``"0x6064"``, ``0x6064`` or ``[0x60E4, 1]`` -> ObjectRef (index 0x1000..0xFFFF, sub 0..255)."""
    try:
        if isinstance(value, str):
            index_text, _, sub_text = value.strip().partition(":")
            index, sub = int(index_text, 0), int(sub_text, 0) if sub_text else 0
        elif isinstance(value, int) and not isinstance(value, bool):
            index, sub = value, 0
        elif isinstance(value, list | tuple) and len(value) == 2 and all(type(v) is int for v in value):
            index, sub = value
        else:
            raise ValueError
    except ValueError:
        raise ConfigError(f"{path}: expected an object like '0x60E4:1', got {_short(value)}") from None
    if not (0x1000 <= index <= 0xFFFF and 0 <= sub <= 0xFF):
        raise ConfigError(f"{path}: object index must be in 0x1000..0xFFFF and sub-index in 0..255, "
                          f"got {_short(value)}")
    return ObjectRef(index, sub)


def _build(cls: Any, data: Any, path: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        sub = f"{path}.{key}" if path else str(key)
        if key not in fields:
            near = [n for n in fields if _similar(str(key), n)]
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"{sub}: unknown key{hint}")
        kwargs[key] = _coerce(value, hints[key], sub)
    missing = [
        n for n, f in fields.items()
        if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{path + '.' if path else ''}{missing[0]}: required key missing")
    return cls(**kwargs)


def _similar(a: str, b: str) -> bool:
    a, b = a.lower(), b.lower()
    if a == b:
        return True
    if abs(len(a) - len(b)) > 2:
        return False
    # Levenshtein distance <= 2
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i]
        for j, cb in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1] <= 2


def from_mapping(data: Any, source: str = "config", base: Path | None = None) -> RunConfig:
    """Build and validate; ``base``: the folder relative paths (``drive.profile``, ``drive.eds``) are relative to
    (default: the current folder). The profile's keys become the drive section's defaults; both paths come out
    absolute, so that the resolved config written to a run folder loads the same from anywhere. Old key names
    load as their new ones (:mod:`flexrt.config.renamed`)."""
    base = Path.cwd() if base is None else base
    data = renamed(data, source)
    if isinstance(data, dict) and isinstance(data.get("drive"), dict):
        data = {**data, "drive": _with_profile(data["drive"], base)}
    return validate(_build(RunConfig, data, ""))


def _with_profile(drive: dict[str, Any], base: Path) -> dict[str, Any]:
    drive = dict(drive)
    if isinstance(drive.get("eds"), str):
        drive["eds"] = str(_resolve(base, drive["eds"], "drive.eds"))
    profile = drive.get("profile")
    if not isinstance(profile, str):
        return drive
    path = _resolve(base, profile, "drive.profile")
    drive["profile"] = str(path)
    values = read_yaml(path, "drive.profile", profile)
    if not isinstance(values, dict):
        raise ConfigError(f"drive.profile: {profile} must be a mapping of drive keys")
    if "profile" in values:
        raise ConfigError(f"drive.profile: {profile} names another profile (profiles do not nest)")
    if isinstance(values.get("eds"), str):
        values["eds"] = str(_resolve(path.parent, values["eds"], "drive.eds"))
    return {**values, **drive}


def _resolve(base: Path, name: str, key: str) -> Path:
    """``base / name`` made absolute; ConfigError ``key: ...`` for a name no file can have (a NUL, too long)."""
    try:
        return (base / name).resolve()
    except (OSError, ValueError) as e:
        raise ConfigError(f"{key}: not a usable path ({getattr(e, 'strerror', None) or e})") from None


def load_config(path: str | Path) -> RunConfig:
    """Read and validate a YAML run configuration; raises ConfigError with the key path on any mistake."""
    p = Path(path)
    return from_mapping(with_base(renamed(read_yaml(p, str(path)), str(path)), p), str(path), p.resolve().parent)


def to_mapping(cfg: Any) -> Any:
    """Plain-data form (for the resolved config written to a run folder)."""
    if isinstance(cfg, ObjectRef):
        return str(cfg)
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_mapping(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, dict):
        return {k: to_mapping(v) for k, v in cfg.items()}
    if isinstance(cfg, tuple | list):
        return [to_mapping(v) for v in cfg]
    if isinstance(cfg, complex):
        return str(cfg)
    return cfg
