"""``flexrt faults``: the fault campaign, one short ``flexrt hil`` bench per row, measured and judged.

Per row (:func:`run_row`): the row's faults join ``faults.schedule`` of the config (the emulator plays the drive-side
ones, :mod:`emulator.faultplayer`), an :class:`~flexrt.app.campaign.injector.Injector` plays the foreign node and the
signals, :func:`~flexrt.app.bench.hil.run_hil` runs the bench in ``DIR/<row>`` (without the offline comparison), then
:mod:`flexrt.app.campaign.check` reads the run folder back and :func:`flexrt.app.campaign.rows.judge` gives the verdict.
A row whose bench cannot start (the machine's bench lock held by another bench) waits for it up to :data:`LOCK_WAIT`.
The results go to ``DIR/faults.json`` and the table to ``DIR/faults.md`` (and stdout), after each row; an interruption
(Ctrl-C, SIGTERM) stops the row's bench as ``flexrt hil`` does and ends the campaign.

Live status (one line, rewritten in place on a terminal; otherwise at most one line per second): the row, the
controller's own status line (control time, RMS e1 so far, missed, late: ``hil.status_period``).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flexrt.app.bench.hil import HilResult, run_hil
from flexrt.app.campaign.check import RECORDS_WITHIN, measure, read_evidence, survivors
from flexrt.app.campaign.injector import Injector
from flexrt.app.campaign.rows import Expect, detected, expectation, judge, standard_rows
from flexrt.app.campaign.table import table
from flexrt.app.supervision.claims import BenchBusy
from flexrt.config import RunConfig
from flexrt.config.faults import CampaignRow, FaultsConfig
from flexrt.errors import ConfigError, FlexrtError
from flexrt.model.build import drive_scaling

LOCK_WAIT = 300.0  # [s] a row waits this long for another bench to finish
STATUS_PERIOD = 0.5  # [s] the controller's status line in a row's bench


class LiveStatus:
    """The one live line of the campaign: ``say`` on a terminal rewrites it in place (``\\r``)."""

    def __init__(self, stream: Any = None, min_interval: float = 1.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval = 0.0 if self.tty else min_interval
        self.prefix = ""
        self._last = -1e9
        self._shown = False

    def update(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last < self.min_interval:
            return
        self._last = now
        line = f"{self.prefix}{text}"
        if self.tty:
            self.stream.write(f"\r\x1b[K{line}")
            self._shown = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.tty and self._shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
        self._shown = False
        self._last = -1e9


def rows_of(cfg: RunConfig, only: str | None) -> tuple[CampaignRow, ...]:
    """The campaign's rows (``faults.campaign``, else the standard ones), or only the one named ``only``."""
    rows = cfg.faults.campaign or standard_rows()
    if only is None:
        return rows
    picked = tuple(r for r in rows if r.name == only)
    if not picked:
        raise ConfigError(f"--only: no row {only!r}; the rows are {', '.join(r.name for r in rows)}")
    return picked


def row_config(cfg: RunConfig, row: CampaignRow) -> RunConfig:
    """The bench's configuration: the row's faults after the schedule's, its duration, a live status line."""
    hil = dataclasses.replace(cfg.hil, duration=row.duration, status_period=STATUS_PERIOD)
    return dataclasses.replace(cfg, hil=hil,
                               faults=FaultsConfig(schedule=cfg.faults.schedule + row.faults, campaign=()))


def run_row(cfg: RunConfig, config_path: Path, row: CampaignRow, out_dir: Path, status: LiveStatus,
            say: Callable[[str], None] = print) -> dict[str, Any]:
    """One bench with ``row``'s faults in ``out_dir``; the measured facts and the verdict (a dict for JSON)."""
    rcfg = row_config(cfg, row)
    injector = Injector(rcfg.faults.schedule, out_dir, rcfg, row.duration)  # the config's own schedule too

    def log(line: str) -> None:
        text = line.strip()
        at = text.find("status: t ")
        if at >= 0:
            status.update(text[at + len("status: "):])
        elif text.startswith("flexrt hil: note") or "waiting" in text:
            status.update(text)

    injector.start()
    res: HilResult | None = None
    error: str | None = None
    try:
        res = _bench(rcfg, config_path, out_dir, log, status, injector)
    except FlexrtError as e:
        error = str(e)
    finally:
        injector.stop()
        status.done()
    return assess(rcfg, row, out_dir, injector, res, error)


def _bench(cfg: RunConfig, config_path: Path, out_dir: Path, log: Callable[[str], None], status: LiveStatus,
           injector: Injector) -> HilResult:
    end = time.monotonic() + LOCK_WAIT
    while True:
        try:
            return run_hil(cfg, config_path, out_dir, log=log, echo_children=True, report=False, watch=injector)
        except BenchBusy as e:
            if time.monotonic() > end:
                raise
            status.update(f"waiting: {e}")
            time.sleep(1.0)


def _t_inj(row: CampaignRow, began: dict[str, float], injector: Injector) -> float | None:
    times = [began[f.kind] for f in row.faults if f.kind in began]
    times += [e["mono"] for e in injector.events
              if e["kind"] == "foreign_node" or (e["kind"] == "signal" and e["signal"] in ("SIGKILL", "SIGSTOP")
                                                  and e.get("what") != "ended: stopped for good")]
    return min(times) if times else None


def assess(cfg: RunConfig, row: CampaignRow, out_dir: Path, injector: Injector, res: HilResult | None,
           error: str | None) -> dict[str, Any]:
    """Read the row's run folder back and judge it against the first fault's expectation."""
    ev = read_evidence(out_dir)
    expect: Expect = expectation(row.faults[0], cfg) if row.faults else Expect("none", None, None)
    t_inj = _t_inj(row, ev.began, injector)
    d = cfg.drive
    max_torque = d.rated_torque_mNm / 1000.0 * d.max_torque_permille / 1000.0
    kinds = {f.kind for f in row.faults} | {getattr(f.params, "frame", None) for f in row.faults}
    by_count = not kinds & {"encoder_glitch", "encoder_stuck", "sync"}  # wrong counts by design; foreign SYNCs
    m = measure(ev, t_inj, cfg.period, max_torque, expect.drive_alive,
                drive_scaling(cfg).link_rad if by_count else None)
    lag_rec, lag_drv = m.get("records_end_before_fault_ms"), m.get("drive_end_before_fault_ms")
    m["records_ok"] = (lag_rec is not None and lag_rec <= RECORDS_WITHIN * 1e3 and lag_drv is not None
                       and lag_drv <= RECORDS_WITHIN * 1e3)
    m["records_from"] = "records.npz" if (out_dir / "records.npz").exists() else "records.stream"
    m["survivors"] = survivors(injector.pids, out_dir)
    timing = ev.timing
    completed = bool(timing.get("completed")) and res is not None and res.exit_codes.get("controller") == 0
    message = (res.controller_error if res is not None else None) or timing.get("error") or error
    if message is None and expect.detector == "drive":
        message = m.get("drive_reaction")
    why = judge(m, expect, not completed, message)
    if error is not None:
        why.insert(0, f"bench: {error}")
    if injector.error is not None:
        why.insert(0, f"injector: {injector.error}")
    return {"name": row.name, "faults": [f.describe() for f in row.faults], "expect": expect.text(),
            "bound": expect.bound, "detected_at_cycle": detected(m, expect), "completed": completed,
            "reaction": message, "exit_codes": res.exit_codes if res is not None else None,
            "missed": timing.get("missed"), "late_frames": timing.get("late_frames"),
            "injections": injector.events, "pids": injector.pids, "measured": m,
            "verdict": "interrupted" if res is not None and res.interrupted else "pass" if not why else "fail",
            "why": why, "out_dir": str(out_dir), "interrupted": res is not None and res.interrupted}


def run_campaign(cfg: RunConfig, config_path: Path, out_dir: Path, only: str | None = None,
                 say: Callable[[str], None] = print, status: LiveStatus | None = None) -> list[dict[str, Any]]:
    """Every row (or ``only``) in ``out_dir/<row>``; writes ``faults.json`` and ``faults.md``; the results."""
    rows = rows_of(cfg, only)
    status = status or LiveStatus()
    out_dir.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    for i, row in enumerate(rows, 1):
        status.prefix = f"flexrt faults: [{i}/{len(rows)}] {row.name}: "
        r = run_row(cfg, config_path, row, out_dir / row.name, status, say)
        results.append(r)
        say(f"flexrt faults: [{i}/{len(rows)}] {row.name}: {r['verdict']}"
            + (f" ({'; '.join(r['why'])})" if r["why"] else ""))
        (out_dir / "faults.json").write_text(json.dumps({"rows": results}, indent=2, default=str) + "\n")
        if r["interrupted"]:  # Ctrl-C / SIGTERM: the bench stopped cleanly; no further row
            break
    (out_dir / "faults.md").write_text(table(results) + "\n")
    if results and results[-1]["interrupted"]:
        raise KeyboardInterrupt
    return results
