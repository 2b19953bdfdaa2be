"""Opening CAN buses: python-can with the configured interface, or ``auto`` (vcan0 if up, else a loopback server).

:func:`resolve_bus` turns a :class:`~flexrt.config.BusConfig` into a concrete one (starting the embedded loopback
server if needed, owned by the returned :class:`ResolvedBus`); :func:`open_bus` opens one python-can Bus on a
concrete configuration. Several Bus objects (bring-up, cycle, logger) can be opened on one resolved bus.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import can

from flexrt.bus.loopback import LoopbackServer
from flexrt.config import BusConfig
from flexrt.errors import BusError

IFF_UP = 0x1


def vcan0_up(sysfs: Path = Path("/sys/class/net")) -> bool:
    """True if a network interface ``vcan0`` exists and is administratively up."""
    try:
        flags = int((sysfs / "vcan0" / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & IFF_UP)


def describe(bus_cfg: BusConfig) -> str:
    """One-line description, e.g. ``socketcan:vcan0``."""
    return f"{bus_cfg.interface}:{bus_cfg.channel}" if bus_cfg.channel is not None else bus_cfg.interface


class ResolvedBus:
    """A concrete bus configuration, plus the loopback server it runs on (if any); a context manager.

    ``config`` has a real interface (never ``auto``); ``kind`` says how it was chosen: ``configured``,
    ``vcan0`` or ``loopback``. Leaving the context stops an embedded server.
    """

    def __init__(self, config: BusConfig, kind: str, server: LoopbackServer | None = None) -> None:
        self.config = config
        self.kind = kind
        self.server = server
        text = describe(config)
        if kind == "loopback" and server is not None:
            text += f" (embedded loopback hub, python-can-remote protocol, pid {server.pid})"
        elif kind == "vcan0":
            text += " (auto: vcan0 is up)"
        self.description = text

    @property
    def logs_bus(self) -> bool:
        """The embedded server writes the bus log itself (no logging client needed)."""
        return self.server is not None and self.server.bus_log is not None

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> ResolvedBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def resolve_bus(bus_cfg: BusConfig, server_log: Path | None = None, bus_log: Path | None = None) -> ResolvedBus:
    """Resolve ``auto``: socketcan vcan0 when it is up, else start an embedded loopback server (127.0.0.1).

    ``bus_log``: an embedded server writes the bus log (every frame, candump -L) itself, in its own process
    (``ResolvedBus.logs_bus`` is then True); on any other bus the caller logs with a client Bus of its own.
    """
    if bus_cfg.interface != "auto":
        return ResolvedBus(bus_cfg, "configured")
    if vcan0_up():
        return ResolvedBus(BusConfig("socketcan", "vcan0", dict(bus_cfg.options)), "vcan0")
    server = LoopbackServer(log=server_log, bus_log=bus_log).start()
    return ResolvedBus(BusConfig("remote", server.url, {}), "loopback", server)


def with_override(bus_cfg: BusConfig, interface: str | None, channel: str | None) -> BusConfig:
    """``bus_cfg`` with the command line's ``--interface`` / ``--channel`` applied."""
    if interface is None and channel is None:
        return bus_cfg
    if interface is not None and interface != bus_cfg.interface:
        # another interface: the configured options belong to the configured one
        return BusConfig(interface, channel, {})
    return dataclasses.replace(bus_cfg, channel=channel if channel is not None else bus_cfg.channel)


def open_bus(bus_cfg: BusConfig, can_filters: list[dict[str, Any]] | None = None,
             receive_own_messages: bool = False) -> can.BusABC:
    """A python-can Bus with interface, channel and options passed as-is; BusError (one line) if it fails.

    ``receive_own_messages``: the Bus gets back every frame it sends, in bus order (the control loop's evidence of
    where its SYNC sat among the drive's frames: :mod:`flexrt.master.cycle.ownframes`).

    ``auto`` is accepted only when vcan0 is up; otherwise resolve it first with :func:`resolve_bus` so that every
    Bus of a run shares the same loopback server.
    """
    if bus_cfg.interface == "auto":
        if not vcan0_up():
            raise BusError("bus interface 'auto': vcan0 is not up; resolve_bus() must start the loopback server")
        bus_cfg = BusConfig("socketcan", "vcan0", dict(bus_cfg.options))
    kwargs: dict[str, Any] = dict(bus_cfg.options)
    if can_filters is not None:
        kwargs["can_filters"] = can_filters
    if receive_own_messages:
        kwargs["receive_own_messages"] = True
    try:
        return can.Bus(interface=bus_cfg.interface, channel=bus_cfg.channel, **kwargs)
    except Exception as e:  # python-can raises many types here (CanError, OSError, ValueError, ImportError)
        text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise BusError(f"cannot open CAN bus {describe(bus_cfg)}: {text}") from None


def exact_filters(can_ids: list[int]) -> list[dict[str, Any]]:
    """python-can filters accepting exactly these 11-bit identifiers."""
    return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in can_ids]
