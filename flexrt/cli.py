"""``flexrt`` command line: user mistakes and safe stops end with one line on stderr and a non-zero exit."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import re
import sys
from typing import NoReturn

# One BLAS thread (before numpy loads OpenBLAS): flexrt's matrices are small, and OpenBLAS's idle threads spin
# after each call, taking CPU from the compiled batch's threads and from the bench's real-time processes
# (flexrt sim --monte-carlo 200: ~0.5 s of CPU; benchmarks/bench_sim_mc.py). Set it to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from flexrt.errors import FlexrtError

# Subcommand modules under flexrt.commands, each with register(subparsers)
COMMANDS = ("init", "sim", "check", "identify", "tune", "run", "hil", "vcan", "probe", "recover", "faults",
            "replay")


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``flexrt sim: --seed: invalid int value: 'x'``), exit 2."""

    def error(self, message: str) -> NoReturn:
        message = re.sub(r"^argument (\S+?)(/\S+)?: ", r"\1: ", message)
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def version() -> str:
    """The installed distribution's version (package metadata); ``unknown`` for a tree that was never installed."""
    try:
        return importlib.metadata.version("flexrt")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="flexrt", description=__doc__)
    parser.add_argument("--version", action="version", version=f"flexrt {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"flexrt.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"flexrt.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlexrtError as e:
        print(f"flexrt {args.command}: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"flexrt {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
