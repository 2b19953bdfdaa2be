"""Event counts of the emulated drive over a run (one shared instance per node, incremented by its parts)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class DriveCounters:
    """Event counts since start-up; never reset (NMT resets included). Subs 1..5 of 0x2000 read the first five."""

    syncs: int = 0  # SYNC frames handled
    rpdos: int = 0  # RPDOs of the configured length received (applied or pending)
    malformed_rpdos: int = 0  # RPDOs of the wrong length (not applied)
    ignored_frames: int = 0  # frames the node has no use for (unknown COB-ID, wrong DLC, RTR, 29-bit, ...)
    emcys: int = 0  # EMCY frames sent
    sdo_requests: int = 0  # SDO requests served
    watchdog_events: int = 0  # SYNC, RPDO or heartbeat watchdogs fired
    send_errors: int = 0  # frames the bus refused
    internal_errors: int = 0  # exceptions while handling a frame (the frame is dropped, the node goes on)
    unanswered_syncs: int = 0  # SYNCs got to too late to answer (emulator.reply_deadline_fraction): no TPDOs
