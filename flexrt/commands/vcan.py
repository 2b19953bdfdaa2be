"""``flexrt vcan up|down|status [CHANNEL]``: virtual SocketCAN for the bench on Linux."""

from __future__ import annotations

import argparse
from typing import Any

from flexrt.bus.vcan import VcanError, vcan_down, vcan_status, vcan_up
from flexrt.config.overrides import check_flag
from flexrt.errors import FlexrtError


class VcanCommandError(FlexrtError):
    exit_code = 2


def register(sub: Any) -> None:
    p = sub.add_parser("vcan", help="create / remove / query a virtual SocketCAN interface (root)")
    p.add_argument("action", choices=("up", "down", "status"), help="create, remove or query the interface")
    p.add_argument("channel", nargs="?", default="vcan0", help="the interface's name (default: vcan0)")
    p.add_argument("--txqueuelen", type=int, help="with up: transmit queue length")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_flag(args.txqueuelen, "[1, 1000000] frames", "--txqueuelen")
    try:
        if args.action == "up":
            vcan_up(args.channel, args.txqueuelen)
            print(f"{args.channel}: up")
        elif args.action == "down":
            vcan_down(args.channel)
            print(f"{args.channel}: removed")
        else:
            print(f"{args.channel}: {vcan_status(args.channel)}")
    except VcanError as e:
        raise VcanCommandError(str(e)) from None
    return 0
