"""The one config factory of the tests: a small valid :class:`~flexrt.config.RunConfig` with overrides.

:func:`drive_config` builds it for one of the real drives' published EDS/DCF files in ``../shared/drives/``
(:data:`REAL_DRIVES`: the file's identity, its link encoder object and its torque scale), which the emulated drive
then plays.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from flexrt.config import RunConfig, from_mapping

ROOT = Path(__file__).resolve().parents[2]
DRIVES_DIR = ROOT.parent / "shared" / "drives"  # beside the clone (CI has a copy of shared/ there too)

# short runs, quick bring-up timeouts, no real-time scheduling: what the lockstep and process tests need
TEST_HIL = {"duration": 0.2}
TEST_SUPERVISION = {"max_missed": 5, "sdo_timeout": 0.5, "bootup_timeout": 0.5}
TEST_REALTIME = {"enabled": False}

# drive section keys per real file: identity ([DeviceInfo]), the link encoder object (INTEGER32, TPDO-mappable
# where the drive has one), resolutions and torque scale as the file has them
REAL_DRIVES: dict[str, dict[str, Any]] = {
    "maxon-epos4.eds": {"vendor_id": 0xFB, "product_code": 0x61500000, "link_position": "0x60E4:1",
                        "link_resolution": None, "motor_resolution": None, "torque_scale": "rated_torque"},
    "elmo-gold.dcf": {"vendor_id": 0x9A, "product_code": 0x00030923, "link_position": "0x20A0:0",
                      "link_resolution": None, "motor_resolution": "0x608F:1", "torque_scale": "rated_torque"},
    "nanotec-c5e.eds": {"vendor_id": 0x26C, "product_code": 0x11, "link_position": "0x60E4:1",
                        "link_resolution": "0x60E6:1", "motor_resolution": "0x608F:1",
                        "torque_scale": "rated_current", "rated_current": "0x203B:1", "torque_constant": 0.1},
    # no CST; 0x208D "auxiliary encoder position" is its INTEGER32 for a second encoder
    "technosoft-ipos.eds": {"vendor_id": 0x1A3, "product_code": 0, "link_position": "0x208D:0",
                            "link_resolution": None, "motor_resolution": None, "torque_scale": "rated_torque"},
}
CST_DRIVES = ("maxon-epos4.eds", "elmo-gold.dcf", "nanotec-c5e.eds")


def make_config(rate_hz: float = 1000.0, *, drive: dict[str, Any] | None = None,
                emulator: dict[str, Any] | None = None, hil: dict[str, Any] | None = None,
                supervision: dict[str, Any] | None = None, realtime: dict[str, Any] | None = None,
                **sections: Any) -> RunConfig:
    """A valid config: one ``cfb_paper`` controller, the emulator on its ``sync`` clock, a smooth-step reference,
    :data:`TEST_HIL`, :data:`TEST_SUPERVISION`, :data:`TEST_REALTIME`; ``drive``, ``emulator``, ``hil``,
    ``supervision`` and ``realtime`` update those sections, other keyword sections replace theirs."""
    data: dict[str, Any] = {
        "rate_hz": rate_hz,
        # the filter and observer within Nyquist (pi x rate_hz) at the slow rates some tests run at
        "controllers": {"c": {"kind": "cfb_paper", "filter": {"wn": min(800.0, 0.5 * math.pi * rate_hz)},
                              "observer": {"design": {"radius": min(400.0, 0.5 * math.pi * rate_hz)}}}},
        "reference": {"kind": "smooth_step", "start": 0.0, "end": 0.5, "t0": 0.0, "rise_time": 0.1},
        "drive": dict(drive or {}),
        "emulator": {"clock": "sync", **(emulator or {})},
        "hil": {**TEST_HIL, **(hil or {})},
        "supervision": {**TEST_SUPERVISION, **(supervision or {})},
        "realtime": {**TEST_REALTIME, **(realtime or {})},
    }
    data.update(sections)
    return from_mapping(data)


def real_drive(name: str) -> Path:
    """The published EDS/DCF file ``name`` of ``../shared/drives/`` (never copied into the repo); where it is
    missing (a plain clone, no ``shared/`` beside it) the test calling this is skipped, naming the file."""
    path = DRIVES_DIR / name
    if not path.is_file():
        pytest.skip(f"vendor file {name} not found: {path} (shared/drives/ beside the clone)")
    return path.resolve()  # as the config resolves drive.eds (shared/ may be a link)


def drive_config(name: str, *, drive: dict[str, Any] | None = None, **options: Any) -> RunConfig:
    """:func:`make_config` for the real drive file ``name`` (a key of :data:`REAL_DRIVES`), ``drive`` keys last."""
    return make_config(drive={"eds": str(real_drive(name)), **REAL_DRIVES[name], **(drive or {})}, **options)
