"""``flexrt run CONFIG``: bring the drive up, run the control cycle on the CAN bus, stop safely, write the records.

Writes ``records.npz`` (per-cycle records, see :mod:`flexrt.master.records`) and ``timing.json`` into ``--out``
whatever happens; a watchdog stop or a bring-up failure then ends with one line and a non-zero exit.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from flexrt.commands.busargs import add_bus_options, bus_of
from flexrt.commands.outdir import run_folder
from flexrt.config import load_config
from flexrt.config.overrides import with_flags
from flexrt.errors import ConfigError

LIVE_PORT = 8765  # Foxglove's usual port (flexrt.recording.live.DEFAULT_PORT)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("run", help="bring up the drive over CANopen and run the control loop",
                              description=__doc__)
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-run)")
    p.add_argument("--duration", type=float, default=None, help="seconds of control (default hil.duration)")
    p.add_argument("--dry-run", action="store_true",
                   help="the whole bring-up but the NMT start, then the drive left as found (what it would write)")
    p.add_argument("--excite", action="store_true",
                   help="play the identification excitation (identify: section) instead of the controller; "
                        "flexrt identify runs it")
    p.add_argument("--live", type=int, nargs="?", const=LIVE_PORT, default=None, metavar="PORT",
                   help=f"serve the running loop to Foxglove on ws://127.0.0.1:PORT (default {LIVE_PORT})")
    p.add_argument("--no-mcap", action="store_true",
                   help="no run.mcap of its own (flexrt hil records the whole bench)")
    add_bus_options(p)
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.excite:  # the run as flexrt identify makes it (idempotent): both encoders, the hold's reference, length
        from flexrt.ident.excitestep import identification_config

        cfg = identification_config(cfg)
    cfg = with_flags(cfg, {"hil.duration": ("--duration", args.duration)})
    bus_cfg = bus_of(cfg.bus, args)
    if args.dry_run:  # no run folder: nothing runs
        from flexrt.app.run import dry_run

        report = dry_run(cfg, bus_cfg)
        print("\n".join(report.lines()))
        failure = report.failure()
        if failure is not None:
            raise failure
        return 0
    if args.live is not None and args.no_mcap:
        raise ConfigError("--live needs the run's recorder: drop --no-mcap")
    out = args.out or Path("runs") / f"{cfg.name}-run"
    if args.live is not None:
        from flexrt.app.bench.recording import check_live_port

        check_live_port(args.live)
    from flexrt.app.run import execute, print_summary  # once the input is valid (commands/__init__.py)
    from flexrt.app.supervision.interrupts import terminate_interrupts
    from flexrt.ident.excitestep import excitation_factory

    # the whole command is the exit path's scope: a repeated SIGTERM (one per thread of a dying parent) cannot end
    # the process between the run's clean-up and its files
    with run_folder(out, "--out" if args.out else "run folder"), terminate_interrupts():
        outcome = execute(cfg, out, duration=args.duration, bus_cfg=bus_cfg, log=print,
                          step_factory=excitation_factory if args.excite else None, mcap=not args.no_mcap,
                          live=args.live)
        print_summary(outcome)
    if outcome.error is not None:
        raise outcome.error
    result = outcome.result
    if result is not None and result.signal is not None:
        print(f"flexrt run: {result.reason}", file=sys.stderr)
        return 128 + result.signal
    return 0
