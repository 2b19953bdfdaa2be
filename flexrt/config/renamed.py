"""Config keys that moved: the old ``hil.X`` keys of the real drive's supervision and the real-time settings.

Supervision and real-time settings serve ``flexrt run`` on a real drive as much as the bench, so they left ``hil:``
for :class:`~flexrt.config.operation.SupervisionConfig` (``supervision:``) and
:class:`~flexrt.config.operation.RealtimeConfig` (``realtime:``). A file that still uses an old key loads as if it
used the new one, with a one-line note on stderr, once per key and process: ``note: my.yaml: hil.cpu is now
realtime.cpu (the old key still loads)``. Each file of an ``extends:`` chain is renamed on its own, before the
merge, so that an old key in a file overrides the new key of the file it extends. Giving the old and the new key in
one file is an error naming both.
"""

from __future__ import annotations

import sys
from typing import Any

from flexrt.errors import ConfigError

SUPERVISION = ("deadline_fraction", "max_missed", "max_following_error", "torque_actual_band", "torque_actual_cycles",
               "recovery_step", "recovery_samples", "recovery_gap", "innovation_gate", "innovation_growth",
               "max_sync_lateness", "frozen_samples", "frozen_speed", "position_limits", "sdo_timeout",
               "bootup_timeout")
REALTIME = ("cpu", "bus_cpu", "bus_priority", "emulator_cpu", "emulator_priority", "cpu_latency_us", "poll_cpus")

#: old dotted key -> new dotted key
RENAMED: dict[str, str] = {
    **{f"hil.{k}": f"supervision.{k}" for k in SUPERVISION},
    "hil.realtime": "realtime.enabled",
    **{f"hil.{k}": f"realtime.{k}" for k in REALTIME},
}
_noted: set[str] = set()


def renamed(data: Any, source: str) -> Any:
    """The YAML document ``data`` (of file ``source``) with every old key moved to its new place, noted on stderr
    (once per key and process); ConfigError when a file gives both. ``data`` itself is not changed."""
    if not isinstance(data, dict) or not isinstance(data.get("hil"), dict):
        return data
    old = [k for k in data["hil"] if f"hil.{k}" in RENAMED]
    if not old:
        return data
    out = {**data, "hil": {k: v for k, v in data["hil"].items() if k not in old}}
    for key in old:
        new = RENAMED[f"hil.{key}"]
        section, name = new.split(".")
        target = out.get(section)
        if target is None:
            target = {}
        elif not isinstance(target, dict):
            raise ConfigError(f"{section}: expected a mapping, got {type(target).__name__}")
        if name in target:
            raise ConfigError(f"hil.{key}: the old name of {new}, which is given too (remove hil.{key})")
        out[section] = {**target, name: data["hil"][key]}
        if key not in _noted:
            _noted.add(key)
            print(f"note: {source}: hil.{key} is now {new} (the old key still loads)", file=sys.stderr)
    return out
