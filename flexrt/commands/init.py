"""``flexrt init DIR``: copy the shipped configs (``default.yaml``, the others that extend it, the drive profiles
in ``drives/``) into a folder of your own, to run and edit from anywhere: ``flexrt hil DIR/default.yaml``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flexrt.config.packaged import copy_shipped


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("init", help="copy the shipped configs into DIR (to edit and run from anywhere)",
                              description=__doc__)
    p.add_argument("dir", type=Path, help="the folder to copy them into (made if missing)")
    p.add_argument("--force", action="store_true", help="overwrite shipped configs already in DIR")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    written = copy_shipped(args.dir, force=args.force)
    print(f"flexrt init: {len(written)} configs in {args.dir} (the drive profiles in {args.dir / 'drives'})")
    print(f"  try: flexrt check {args.dir / 'default.yaml'}; flexrt hil {args.dir / 'default.yaml'} --duration 5")
    return 0
