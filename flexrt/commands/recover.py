"""``flexrt recover RUN_DIR``: the finished form of a run folder whose processes died (SIGKILL, a crash, a lost
machine session), from its recording.

Writes each missing ``records.npz`` / ``plant.npz`` from ``run.mcap`` (or, where it holds no such rows, from
``records.stream`` / ``plant.stream``: :mod:`flexrt.app.bench.recover`) (and a
``timing.json`` of the records where the controller wrote none), one line each; then, where the folder has its
``config.yaml`` and both records but no ``metrics.json`` yet, the bench report ``flexrt hil`` would have written
(trace, metrics with the offline simulation, plots, timing.png). Exit 2 if RUN_DIR is not a folder or holds
neither an ``.npz``, a stream nor ``run.mcap``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from flexrt.errors import ConfigError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("recover", help="rebuild a run folder's .npz files from its recording after a crash",
                              description=__doc__)
    p.add_argument("run_dir", type=Path, help="the run folder (runs/<name>-hil)")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    out: Path = args.run_dir
    names = ("records", "plant")
    if not out.is_dir():
        raise ConfigError(f"{out}: not a folder")
    if not (any((out / f"{n}{suffix}").exists() for n in names for suffix in (".npz", ".stream"))
            or (out / "run.mcap").exists()):
        raise ConfigError(f"{out}: no records.npz, plant.npz, their .stream or run.mcap: not a bench run folder")
    from flexrt.app.bench.recover import recover_run_folder  # once the input is valid (commands/__init__.py)

    lines = recover_run_folder(out)
    for line in lines:
        print(f"flexrt recover: {line}")
    if not lines:
        print("flexrt recover: nothing to recover (each .npz is there, or has no recording)")
    records, plant = out / "records.npz", out / "plant.npz"
    if (out / "config.yaml").exists() and records.exists() and plant.exists() and not (out / "metrics.json").exists():
        from flexrt.app.bench.hil import finish_run_folder
        from flexrt.app.bench.report import describe, plot_timing
        from flexrt.config import load_config

        cfg = load_config(out / "config.yaml")
        plot_timing(records, out / "timing.png")
        print(f"flexrt recover: {describe(finish_run_folder(cfg, out, records, plant))}")
    print(f"  -> {out}")
    return 0
