"""The bus override options of the subcommands that talk to a drive (``flexrt run``, ``flexrt probe``)."""

from __future__ import annotations

import argparse

from flexrt.bus.resolve import with_override
from flexrt.config import BusConfig
from flexrt.errors import ConfigError


def add_bus_options(p: argparse.ArgumentParser) -> None:
    """``--interface`` and ``--channel``, overriding the config's ``bus.interface`` / ``bus.channel``."""
    p.add_argument("--interface", default=None, help="python-can interface (overrides bus.interface)")
    p.add_argument("--channel", default=None, help="python-can channel (overrides bus.channel)")


def bus_of(bus: BusConfig, args: argparse.Namespace) -> BusConfig:
    """The config's bus with the command line's overrides applied, its interface checked (:func:`check_interface`)."""
    bus = with_override(bus, args.interface, args.channel)
    check_interface(bus, "--interface" if args.interface is not None else "bus.interface")
    return bus


def check_interface(bus: BusConfig, label: str = "bus.interface") -> None:
    """ConfigError ``label: ...`` unless the interface is ``auto`` or one python-can knows (its plugins included):
    a misspelt interface is a bad input, refused before any run folder or process exists."""
    if bus.interface == "auto":
        return
    import can.interfaces

    if bus.interface not in can.interfaces.VALID_INTERFACES:
        raise ConfigError(f"{label}: unknown python-can interface {bus.interface!r} (auto, or one of "
                          f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))})")
