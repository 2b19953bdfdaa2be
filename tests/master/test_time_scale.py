"""A slow-motion bench (``hil.time_scale``) keeps its heartbeats per period: every heartbeat time written to the
drive and watched by the loop is scaled, so that a busy host which slows a slow-motion bench down does not trip
the heartbeat watchdogs before control begins (the vcan tier runs at time scale 40)."""

from __future__ import annotations

from flexrt.protocol import cia301
from tests.support.config import make_config
from tests.support.rig import Rig


def scaled(scale: float) -> Rig:
    return Rig(make_config(hil={"time_scale": scale}, emulator={"clock": "sync"},
                           drive={"heartbeat_ms": 100, "heartbeat_timeout_ms": 300}))


def test_heartbeat_times_scale_with_the_time_scale() -> None:
    rig = scaled(40.0)
    try:
        objs = rig.drive.objs
        assert objs.stored(cia301.OD_PRODUCER_HEARTBEAT, 0) == 4000  # 0x1017: 100 ms x 40
        entry = objs.stored(cia301.OD_CONSUMER_HEARTBEAT, 1)
        assert entry & 0xFFFF == 12000 and (entry >> 16) & 0xFF == rig.session.master_id  # 0x1016: 300 ms x 40
        assert rig.loop.cycle.heartbeat_timeout == 12.0  # max(3 x 4 s, 12 s)
    finally:
        rig.close()


def test_real_time_keeps_the_configured_heartbeats() -> None:
    rig = scaled(1.0)
    try:
        assert rig.drive.objs.stored(cia301.OD_PRODUCER_HEARTBEAT, 0) == 100
        assert rig.loop.cycle.heartbeat_timeout == 0.3
    finally:
        rig.close()


def test_the_scaled_time_fits_the_objects_u16() -> None:
    assert make_config(hil={"time_scale": 1000.0}, emulator={"clock": "sync"}).wall_ms(300) == 65535
