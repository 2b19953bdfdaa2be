"""What one campaign bench shows, measured from its run folder: detection, reaction, torque at stop, records, orphans.

Evidence, all on the machine's CLOCK_MONOTONIC: the controller's records (``records.stream``, readable after a
SIGKILL; cycle c at ``first_deadline_monotonic`` + c T of ``timing.json``, or, without it, at the first SYNC row
of the drive), the drive's rows (``plant.stream``: every SYNC and every reaction of the drive in between), the
emulator's ``fault ... began at`` lines (:mod:`emulator.faultplayer`) and the campaign's own injections
(:mod:`flexrt.app.campaign.injector`). The fault's cycle is the controller cycle in which it took effect; a detection
"at cycle n" is n cycles after it (0: in the same cycle).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.master.records import FLAG_BAD_FRAME, FLAG_LATE_FRAME, FLAG_MISSED, FLAG_STOPPING
from flexrt.protocol import cia301
from flexrt.recording import plant
from flexrt.recording.stream import StreamError, read_stream

RECORDS_WITHIN = 0.100  # [s] the records must reach this close to the fault (the flight recorder's promise)
STALE_WINDOW = 50  # [cycles] after the fault's cycle in which a stale sample used is the fault's doing
_BEGAN = re.compile(r"fault (\w+) began at ([\d.]+) s \(monotonic\)")
_COUNTED = FLAG_MISSED | FLAG_LATE_FRAME | FLAG_BAD_FRAME | FLAG_STOPPING


@dataclass
class Evidence:
    """The run folder read back (rows empty where a file is missing or unreadable; ``problems`` says why)."""

    records: np.ndarray
    drive: np.ndarray
    timing: dict[str, Any]
    began: dict[str, float]  # emulator-side fault kind -> monotonic time it took effect [s]
    t0: float | None  # monotonic time of controller cycle 0 [s]
    problems: list[str] = field(default_factory=list)


def read_evidence(out_dir: Path) -> Evidence:
    problems: list[str] = []
    rows = {}
    for name in ("records", "plant"):
        try:
            rows[name] = read_stream(out_dir / f"{name}.stream").rows
        except (StreamError, OSError) as e:
            rows[name] = np.zeros(0)
            problems.append(f"{name}.stream unreadable: {e}")
    timing: dict[str, Any] = {}
    try:
        timing = json.loads((out_dir / "timing.json").read_text())
    except (OSError, ValueError):
        problems.append("timing.json missing or unreadable")
    began: dict[str, float] = {}
    try:
        for m in _BEGAN.finditer((out_dir / "emulator.log").read_text(errors="replace")):
            began[m.group(1)] = float(m.group(2))  # the last: a folder run again appends to its log
    except OSError:
        problems.append("emulator.log missing")
    t0 = timing.get("first_deadline_monotonic")
    drive = rows["plant"]
    if t0 is None and len(drive):
        sync = drive[drive["kind"] == plant.KIND_SYNC]
        t0 = float(sync["wall"][0]) if len(sync) else None
    return Evidence(rows["records"], drive, timing, began, t0, problems)


def measure(ev: Evidence, t_inj: float | None, period: float, max_torque: float, drive_alive: bool,
            link_rad: Callable[[int], float] | None = None) -> dict[str, Any]:
    """The measured facts of one bench with the fault at monotonic ``t_inj`` [s] (None: it never took effect).

    ``link_rad`` (counts -> rad): also count the stale samples used (:func:`stale_used`); None: not checked."""
    out: dict[str, Any] = {"injected": t_inj is not None, "problems": list(ev.problems)}
    rec, drv = ev.records, ev.drive
    stale = stale_used(rec, drv, link_rad) if link_rad is not None else None
    if stale is not None:
        out["stale_used"] = len(stale)  # over the whole run: also those the fault did not cause
    if t_inj is None or ev.t0 is None:
        return out
    c_inj = math.floor((t_inj - ev.t0) / period)
    out["fault_cycle"] = c_inj
    if stale is not None:
        out["stale_after_fault"] = sum(c_inj <= c <= c_inj + STALE_WINDOW for c in stale)
    ctl = rec[rec["cycle"] >= c_inj] if len(rec) else rec
    flagged = ctl[(ctl["flags"] & _COUNTED) != 0] if len(ctl) else ctl
    stops = ctl[(ctl["flags"] & FLAG_STOPPING) != 0] if len(ctl) else ctl
    out["flagged_after"] = int(flagged["cycle"][0] - c_inj) if len(flagged) else None
    out["controller_stop_after"] = int(stops["cycle"][0] - c_inj) if len(stops) else None
    if len(stops):  # the same in samples that arrived (control rows before the stop, missed ones not counted)
        before = ctl[(ctl["cycle"] < stops["cycle"][0]) & (ctl["k"] >= 0)]
        out["controller_stop_after_samples"] = int(((before["flags"] & FLAG_MISSED) == 0).sum())
    control = ctl[ctl["k"] >= 0] if len(ctl) else ctl
    out["saturated_cycles"] = int((np.abs(control["u"]) >= 0.999 * max_torque).sum()) if len(control) else 0
    out["last_command"] = float(rec["u"][-1]) if len(rec) else None
    t_last = ev.t0 + float(rec["cycle"][-1]) * period if len(rec) else None
    out["records_end_before_fault_ms"] = None if t_last is None else round((t_inj - t_last) * 1e3, 1)
    out["drive_end_before_fault_ms"] = (round((t_inj - float(drv["wall"][-1])) * 1e3, 1) if len(drv) else None)
    reactions = [ev.t0 + (c_inj + out["controller_stop_after"]) * period] if len(stops) else []
    drive_t = _drive_reaction(drv, t_inj)
    if drive_t is not None:
        out["drive_reaction_after"] = math.ceil((drive_t[0] - t_inj) / period - 1e-9)
        out["drive_reaction"] = drive_t[1]
        reactions.append(drive_t[0])
    if reactions and drive_alive:
        out.update(_torque_after(drv, min(reactions)))
    return out


def stale_used(rec: np.ndarray, drv: np.ndarray, link_rad: Callable[[int], float]) -> list[int] | None:
    """The cycles of the control rows whose sample's link angle is not the count the drive latched at that row's
    SYNC (record row i sends SYNC i + 1; valid while the controller is the only SYNC producer). A sample at rest
    cannot be told by count, nor harm. None: no rows to compare."""
    if not len(rec) or not len(drv):
        return None
    sync = drv[drv["kind"] == plant.KIND_SYNC]
    counts = dict(zip(sync["sync"].tolist(), sync["link_counts"].tolist(), strict=True))
    used = np.flatnonzero((rec["k"] >= 0) & ((rec["flags"] & (FLAG_STOPPING | FLAG_MISSED)) == 0)
                          & np.isfinite(rec["y"]))
    stale: list[int] = []
    for i in used.tolist():
        c = counts.get(i + 1)
        if c is not None and float(rec["y"][i]) != link_rad(c):
            stale.append(int(rec["cycle"][i]))
    return stale


def _drive_reaction(drv: np.ndarray, t_inj: float) -> tuple[float, str] | None:
    """The drive's first reaction after ``t_inj`` (an EMCY, or leaving Operation enabled): (time, one line)."""
    if not len(drv):
        return None
    before, after = drv[drv["wall"] < t_inj], drv[drv["wall"] >= t_inj]
    if not len(before) or not len(after):
        return None
    emcys, state = int(before["emcys"][-1]), int(before["state"][-1])
    changed = (after["emcys"] > emcys) | (after["state"] != state)
    if not changed.any():
        return None
    r = after[int(np.argmax(changed))]
    code = int(r["error_code"])
    what = (f"drive: EMCY 0x{code:04X} ({cia301.emcy_name(code)}), "
            if r["emcys"] > emcys and code else "drive: ") + plant.state_names(np.array([r["state"]]))[0]
    return float(r["wall"]), what


def _torque_after(drv: np.ndarray, t_react: float) -> dict[str, Any]:
    """When the drive's torque reached 0 after the reaction at ``t_react`` [s], and the most it applied after."""
    after = drv[drv["wall"] >= t_react] if len(drv) else drv
    if not len(after):
        return {"torque_zero_after_ms": None, "torque_after_zero": None, "torque_at_reaction": None}
    zero = np.flatnonzero(after["tau"] == 0.0)
    res: dict[str, Any] = {"torque_at_reaction": float(after["tau"][0])}
    if not len(zero):
        res.update(torque_zero_after_ms=None, torque_after_zero=float(np.abs(after["tau"]).max()))
        return res
    i = int(zero[0])
    res["torque_zero_after_ms"] = round((float(after["wall"][i]) - t_react) * 1e3, 1)
    res["torque_after_zero"] = float(np.abs(after["tau"][i:]).max())
    return res


def survivors(pids: dict[str, int], out_dir: Path) -> list[str]:
    """The bench's processes still alive: those of ``pids`` (not zombies) and any whose command line names
    ``out_dir`` (its children's children included)."""
    alive: list[str] = []
    seen: set[int] = set()
    for name, pid in pids.items():
        if _alive(pid):
            alive.append(f"{name} (pid {pid})")
            seen.add(pid)
    key = os.fsencode(str(out_dir))
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) in seen or int(entry.name) == os.getpid():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if key in cmd and _alive(int(entry.name)):
            text = cmd.replace(b"\0", b" ").decode(errors="replace")[:80]
            alive.append(f"pid {entry.name}: {text}")
    return alive


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"
