"""The standard fault campaign, run as a user runs it (``flexrt faults``), into the results page.

    python benchmarks/fault_campaign.py [--config C] [--out runs/faults] [--page docs/results/faults.md]

Runs ``flexrt faults CONFIG --out OUT`` (every row of the campaign, one short bench each), prints its table, and
with ``--page`` writes it as the page's ``campaign`` block (:mod:`benchmarks.results_page`): the date, the commit,
this machine and its load, the command, the table, and how many rows passed. The rows that failed are named under
the table; what they mean is the page's prose, not this script's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_page import (  # noqa: E402 - the benchmarks folder is not a package
    ROOT,
    block,
    command_line,
    load_average,
    machine,
    preflight,
    publish,
)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "faults")
    p.add_argument("--page", type=Path, help="write the table into this results page's 'campaign' block")
    args = p.parse_args(argv)
    if args.page is not None and not preflight(args.page, "campaign", "fault_campaign"):
        return 2
    start = load_average()
    run = subprocess.run([sys.executable, "-m", "flexrt", "faults", str(args.config), "--out", str(args.out)],
                         cwd=ROOT, text=True, capture_output=True)
    sys.stderr.write(run.stderr)
    table_path = args.out / "faults.md"
    if not table_path.exists():
        print(f"fault_campaign: flexrt faults wrote no table (exit {run.returncode})", file=sys.stderr)
        return 1
    table = table_path.read_text()
    print(table)
    rows = json.loads((args.out / "faults.json").read_text())["rows"]
    failed = [r["name"] for r in rows if r["verdict"] != "pass"]
    after = f"{len(rows) - len(failed)} of {len(rows)} rows passed" + (
        f"; failed: {', '.join(f'`{n}`' for n in failed)}." if failed else ".")
    if args.page is not None:
        text = block(table, command_line("benchmarks/fault_campaign.py", argv),
                     machine((start, load_average())), after)
        if not publish(args.page, "campaign", text, "fault_campaign"):
            return 2
    return run.returncode  # 1 when a row failed: the page says which


if __name__ == "__main__":
    sys.exit(main())
