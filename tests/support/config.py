"""The one config factory of the tests: a small valid :class:`~flexrt.config.RunConfig` with overrides."""

from __future__ import annotations

from typing import Any

from flexrt.config import RunConfig, from_mapping

# short runs, quick bring-up timeouts, no real-time scheduling: what the lockstep and process tests need
TEST_HIL = {"duration": 0.2, "max_missed": 5, "sdo_timeout": 0.2, "bootup_timeout": 0.5, "realtime": False}


def make_config(rate_hz: float = 1000.0, *, drive: dict[str, Any] | None = None,
                emulator: dict[str, Any] | None = None, hil: dict[str, Any] | None = None,
                **sections: Any) -> RunConfig:
    """A valid config: one ``cfb_paper`` controller, the emulator on its ``sync`` clock, a smooth-step reference,
    :data:`TEST_HIL`; ``drive``, ``emulator`` and ``hil`` update those sections, other keyword sections replace
    theirs."""
    data: dict[str, Any] = {
        "rate_hz": rate_hz,
        "controllers": {"c": {"kind": "cfb_paper", "observer": {"design": {"radius": 400.0}}}},
        "reference": {"kind": "smooth_step", "start": 0.0, "end": 0.5, "t0": 0.0, "rise_time": 0.1},
        "drive": dict(drive or {}),
        "emulator": {"clock": "sync", **(emulator or {})},
        "hil": {**TEST_HIL, **(hil or {})},
    }
    data.update(sections)
    return from_mapping(data)
