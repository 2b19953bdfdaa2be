"""``flexrt hil CONFIG``: the emulated drive and the controller as separate processes on one CAN bus.

Writes into ``--out``: records.npz and timing.json (controller), plant.npz (emulator), bus.log (candump -L),
timing.png, and the logs of each process.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from flexrt.commands.busargs import check_interface
from flexrt.commands.outdir import run_folder
from flexrt.config import load_config
from flexrt.config.overrides import with_flags
from flexrt.errors import HilError
from flexrt.model.build import emulated_extra_delay

LIVE_PORT = 8765  # Foxglove's usual port (flexrt.recording.live.DEFAULT_PORT)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("hil", help="run emulator + controller over CAN (HIL on one machine)",
                              description=__doc__)
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--duration", type=float, default=None, help="seconds of control (default hil.duration)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-hil)")
    p.add_argument("--clock", choices=("wall", "sync"), default=None,
                   help="emulator plant clock (default emulator.clock)")
    p.add_argument("--time-scale", type=float, default=None,
                   help="slow motion: wall period = this x the control period (needs --clock sync)")
    p.add_argument("--live", type=int, nargs="?", const=LIVE_PORT, default=None, metavar="PORT",
                   help=f"serve the running bench to Foxglove on ws://127.0.0.1:PORT (default {LIVE_PORT})")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    cfg = with_flags(load_config(args.config), {"hil.duration": ("--duration", args.duration),
                                                "emulator.clock": ("--clock", args.clock),
                                                "hil.time_scale": ("--time-scale", args.time_scale)})
    check_interface(cfg.bus)
    emulated_extra_delay(cfg)  # a true delay the emulated drive cannot play: refused now, not by its process
    out = args.out or Path("runs") / f"{cfg.name}-hil"
    # the bench's modules only once the input is valid: a bad input is refused at once (commands/__init__.py)
    from flexrt.app.bench.hil import run_hil
    from flexrt.app.bench.report import describe
    from flexrt.app.run import fmt_percentiles
    from flexrt.app.supervision.interrupts import terminate_interrupts

    with run_folder(out, "--out" if args.out else "run folder"), terminate_interrupts():
        # SIGTERM stops the bench as Ctrl-C does: no child left, the run folder written
        res = run_hil(cfg, Path(args.config), out, duration=args.duration, clock=args.clock,
                      time_scale=args.time_scale, live=args.live)
    t = res.timing or {}
    if t:
        frac = t.get("missed_fraction")
        print(f"flexrt hil: {t.get('cycles', 0)} cycles, missed {t.get('missed', 0)}"
              f"{f' ({100 * frac:.3f} %)' if frac is not None else ''}, overruns {t.get('overruns', 0)}, "
              f"{t.get('scheduler')}")
        print(f"  wake lateness      {fmt_percentiles(t.get('wake_lateness_us'))}")
        print(f"  sample-to-command  {fmt_percentiles(t.get('sample_to_command_us'))}")
    if res.summary:
        print(f"  {describe(res.summary)}")
    print(f"  -> {out}")
    if res.interrupted:
        print(f"flexrt hil: interrupted; {t.get('end') or 'the controller had not started'}; run folder kept",
              file=sys.stderr)
        return 130
    ctrl = res.exit_codes.get("controller")
    if ctrl != 0:
        why = res.controller_error or f"exit code {ctrl}"
        raise HilError(f"controller failed: {why} (exit codes: "
                       + ", ".join(f"{k} {v}" for k, v in res.exit_codes.items()) + ")")
    emu = res.exit_codes.get("emulator")
    if emu not in (0, None):
        raise HilError(f"emulator ended with exit code {emu} (see {out / 'emulator.log'})")
    return 0
