"""``flexrt faults CONFIG [--out DIR] [--only NAME]``: the fault campaign, one short bench per row.

Rows: ``faults.campaign`` of the config, else the standard campaign (:mod:`flexrt.app.campaign.rows`). Writes into
``--out`` (default ``runs/<name>-faults``) a run folder per row, ``faults.json`` and the table ``faults.md``, which
is also printed. Exit 0 when every row passes, 1 when one fails, 2 for a bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flexrt.commands.outdir import run_folder
from flexrt.config import load_config


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("faults", help="run the fault campaign: one short bench per fault, judged",
                              description=__doc__)
    p.add_argument("config", help="run configuration (YAML); its faults.campaign rows, else the standard ones")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-faults)")
    p.add_argument("--only", metavar="NAME", default=None, help="run only the row of this name")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    from flexrt.app.campaign.runner import rows_of

    rows_of(cfg, args.only)  # a wrong --only is refused before anything is written
    out = args.out or Path("runs") / f"{cfg.name}-faults"
    from flexrt.app.campaign.runner import run_campaign
    from flexrt.app.campaign.table import table
    from flexrt.app.supervision.interrupts import terminate_interrupts

    # SIGTERM stops the campaign as Ctrl-C does: the bench stops cleanly; a campaign refused before its first row
    # (another bench running) leaves no folder
    with run_folder(out, "--out" if args.out else "run folder"), terminate_interrupts():
        results = run_campaign(cfg, Path(args.config), out, args.only)
    print(table(results))
    failed = [r["name"] for r in results if r["verdict"] != "pass"]
    print(f"flexrt faults: {len(results) - len(failed)} of {len(results)} rows pass -> {out}")
    return 1 if failed else 0
