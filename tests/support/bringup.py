"""Bring-up's parts: an emulated drive served on a virtual channel, a DriveSession against it and a sniffer; and a
factory of them that closes every one it made."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import can

from emulator.drive import DriveNode
from emulator.nmt import NmtState
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig, RunConfig
from flexrt.master.bringup.session import DriveSession, bringup_filters
from tests.support.config import make_config
from tests.support.drive import Bench, Downloads


class Parts:
    """A served emulated drive (built from ``drive_cfg``, default ``cfg``), a bring-up session of ``cfg`` on its
    own bus, a sniffer, and the SDO downloads the drive accepted."""

    def __init__(self, cfg: RunConfig, drive_cfg: RunConfig | None = None, **drive_options: Any) -> None:
        self.cfg = cfg
        self.bench = Bench(drive_cfg or cfg, canopen_master=False, **drive_options)
        self.drive: DriveNode = self.bench.drive
        self.downloads = Downloads(self.drive)
        self.sniffer = can.Bus(interface="virtual", channel=self.bench.channel)
        self.session = DriveSession(cfg, open_bus(BusConfig("virtual", self.bench.channel), bringup_filters(1)))
        self.bench.start()
        self.serving = self.bench.serving().__enter__()

    def wait_nmt(self, state: NmtState, timeout: float = 2.0) -> None:
        """The drive thread reaches NMT ``state`` (an NMT command crosses a thread)."""
        end = time.monotonic() + timeout
        while self.drive.nmt.state is not state and time.monotonic() < end:
            time.sleep(0.001)
        assert self.drive.nmt.state is state

    def on_read(self, fn: Callable[[int, int], None]) -> None:
        """``fn(index, sub)`` at each SDO read the drive serves (in the drive's thread, before it answers)."""
        self.drive.objs.add_read_callback(lambda index, subindex, od: fn(index, subindex))

    def close(self) -> None:
        self.session.close()
        self.serving.__exit__(None, None, None)
        self.bench.close()
        self.sniffer.shutdown()


def parts_factory() -> Iterator[Callable[..., Parts]]:
    """``factory(cfg=None, drive_cfg=None, **drive_options)``: :class:`Parts`, all closed when this ends."""
    made: list[Parts] = []

    def factory(cfg: RunConfig | None = None, drive_cfg: RunConfig | None = None, **drive_options: Any) -> Parts:
        parts = Parts(cfg or make_config(), drive_cfg, **drive_options)
        made.append(parts)
        return parts

    yield factory
    for parts in made:
        parts.close()
