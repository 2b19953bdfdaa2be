"""The bus override options of the subcommands that talk to a drive (``flexrt run``, ``flexrt probe``)."""

from __future__ import annotations

import argparse

from flexrt.bus.resolve import with_override
from flexrt.config import BusConfig


def add_bus_options(p: argparse.ArgumentParser) -> None:
    """``--interface`` and ``--channel``, overriding the config's ``bus.interface`` / ``bus.channel``."""
    p.add_argument("--interface", default=None, help="python-can interface (overrides bus.interface)")
    p.add_argument("--channel", default=None, help="python-can channel (overrides bus.channel)")


def bus_of(bus: BusConfig, args: argparse.Namespace) -> BusConfig:
    """The config's bus with the command line's overrides applied."""
    return with_override(bus, args.interface, args.channel)
