"""``flexrt identify CONFIG --out DIR``: system identification of the arm over the bus (identify: section).

Excites the arm (a bounded multisine or PRBS torque around a held operating point, inside identify.link_limits),
records both encoders and fits I, J, K, MgL and the friction (a1, a2) of the model, with each parameter's
confidence. On the emulator (started as flexrt hil starts it) by default; --drive: the real drive on the config's
bus. Writes identify.json, identified.yaml (a plant: section to paste), validation.png, excitation.png and the
run folder of the excitation (DIR/bench). Exit 0 when every parameter is identified, 1 when some are only of low
confidence (the reasons are printed).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from flexrt.commands.busargs import add_bus_options, bus_of
from flexrt.commands.outdir import run_folder
from flexrt.config import load_config
from flexrt.config.overrides import with_flags


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("identify", help="identify the arm's model over the bus (emulator or drive)",
                              description=__doc__)
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-identify)")
    p.add_argument("--drive", action="store_true",
                   help="excite the real drive on the config's bus instead of starting the emulator")
    p.add_argument("--clock", choices=("wall", "sync"), default=None,
                   help="the emulated plant's clock (default emulator.clock); sync: whole SYNC periods, so the drive "
                        "samples on the k T grid (on a VM the wall clock's latch jitters by tens of microseconds)")
    add_bus_options(p)
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    cfg = with_flags(load_config(args.config), {"emulator.clock": ("--clock", args.clock)})
    cfg = dataclasses.replace(cfg, bus=bus_of(cfg.bus, args))
    out = args.out or Path("runs") / f"{cfg.name}-identify"
    from flexrt.app.identify import identify  # once the input is valid (commands/__init__.py)
    from flexrt.app.supervision.interrupts import terminate_interrupts
    from flexrt.ident.report import table

    with run_folder(out, "--out" if args.out else "run folder"), terminate_interrupts():
        res = identify(cfg, Path(args.config), out, target="drive" if args.drive else "emulator")
    for line in table(res.summary):
        print(f"  {line}")
    print(f"  -> {out}")
    return 0 if res.summary["identified"] else 1
