"""Host stalls: a stop that a gap in the processes' own scheduling caused is reported as that gap, with its length.

When the whole machine stalls (a VM whose vCPUs the host did not run for tens of milliseconds), the drive's
communication watchdogs fire as they would on a real drive (EMCY 0x8250 RPDO timeout, 0x8130 heartbeat loss), or
the controller counts missed samples; the watchdog's own message then blames the master. Each process can tell
from its own scheduling instead:

- the controller, from its records: a cycle woke ``skipped`` whole periods plus ``wake_lateness_us`` after its
  deadline. :func:`controller_stall` finds such a gap (at least :data:`MIN_STALL`) that ended at most
  :data:`STOP_WINDOW` before the stop; ``flexrt run`` then says ``host stall of 48 ms at t=3.21 s: the controller
  was frozen; see README 'Real-time' (<the watchdog's reason>)``;
- the bus (the embedded loopback hub, a process of its own, and its connections), from the controller's records:
  the hub echoes every SYNC back to its sender, so a stop whose last :data:`MIN_STALL` or more of periods brought
  back none of the controller's own SYNCs, after earlier ones had come back, is a bus that carried nothing at all,
  whatever the drive did. :func:`bus_stall` finds that run of periods; ``flexrt run`` says ``host stall of 21 ms
  at t=0.81 s: the bus was frozen (none of the controller's own SYNCs came back, up to the stop); ...``. Only on
  the ``remote`` interface: on a real bus a missing echo is also a bus with no node acknowledging (a drive powered
  off), which is no stall;
- the emulator, from its receive loop (its ``loop gap`` lines, CLOCK_MONOTONIC, see ``emulator/__main__.py``).
  :func:`explain_stop` (``flexrt hil``) matches them against the controller's gap on the same clock: "both
  processes were frozen", or "the emulator was frozen" when only it was.

A miss stop in which the drive's frames did come, but each after its deadline (the controller counts them:
"... the drive answers late"), with no process frozen, is on the bench an emulated drive too slow for the period on
this host (:data:`HOST_SLOW`); so is a lost-communication stop inside a run of SYNCs the emulator got too late to
answer at all (its ``too late to answer`` line, :data:`EMULATOR_LATE`: :data:`HOST_BEHIND`). On a real drive the
stop stays what it says.

The drive's reaction stays a real drive's: nothing here makes a watchdog lenient, it only names the cause.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from flexrt.master.cycle.watchdogs import LATE_ANSWERS
from flexrt.master.records import FLAG_STOPPING
from flexrt.protocol import cia301

MIN_STALL = 0.005  # [s, wall] a scheduling gap this long or longer is a stall
STOP_WINDOW = 0.2  # [s, wall] a stall that ended this long or less before the stop is taken as its cause
README = "see README 'Real-time'"
# the watchdog stops (their messages, flexrt.master.cycle.watchdogs) that a stall of either process makes
STALL_STOPS = (f"code 0x{cia301.EMCY_RPDO_TIMEOUT:04X}", f"code 0x{cia301.EMCY_HEARTBEAT_LOSS:04X}",
               "no samples from drive", "no heartbeat from drive", "reports a fault", "left operation enabled")
CONTROLLER_FROZEN = "the controller was frozen"
# a miss stop whose samples came, but after the deadline, while no process was frozen: on the bench the emulated
# drive (a Python process sharing the bus server's CPU) was too slow for the period on this host
HOST_SLOW = "host too slow: the emulated drive's answers came after the deadline"
BUS_FROZEN = "the bus was frozen (none of the controller's own SYNCs came back, up to the stop)"
EMULATOR_GAP = re.compile(r"loop gap of ([0-9.]+) ms ending at ([0-9.]+) s \(monotonic\)")
# a lost-communication stop inside a run of SYNCs the emulated drive got too late to answer (emulator/__main__.py)
HOST_BEHIND = "host too slow: the emulated drive got {n} SYNCs in a row too late to answer them"
EMULATOR_LATE = re.compile(r"(\d+) SYNCs in a row reached the drive too late to answer, the last at ([0-9.]+) s "
                           r"\(monotonic\)")


@dataclass(frozen=True)
class Stall:
    """A gap in a process's scheduling: from ``t`` [s, run time] for ``length`` [s, wall]; on CLOCK_MONOTONIC from
    ``start`` to ``end`` (None where unknown)."""

    t: float
    length: float
    start: float | None = None
    end: float | None = None


def is_stall_stop(reason: str) -> bool:
    """True for the watchdog stops that a stall makes (lost communication, not a fault of the plant or the law)."""
    return any(s in reason for s in STALL_STOPS)


def stall_message(stall: Stall, frozen: str) -> str:
    return f"host stall of {stall.length * 1e3:.0f} ms at t={stall.t:.2f} s: {frozen}; {README}"


def controller_stall(rec: Mapping[str, np.ndarray], period: float, time_scale: float, control_start_cycle: int,
                     first_deadline: float | None, stopped_at: float | None = None) -> Stall | None:
    """The controller's last stall that ended within :data:`STOP_WINDOW` before the stop (the first row of the
    stop sequence, else the last row), from the records' ``cycle``, ``skipped``, ``wake_lateness_us`` and
    ``flags``; None if there is none. ``first_deadline``: CLOCK_MONOTONIC of cycle 0 (None: unknown).

    A stall can also fall inside the very cycle that stopped (frozen while it waited for its sample, then stopped
    on what had arrived meanwhile): no later wake-up records it. With ``stopped_at`` (CLOCK_MONOTONIC when the stop
    sequence had ended, one period per stop row), the time that cycle took beyond its period is that stall."""
    cycle = np.asarray(rec["cycle"], dtype=float)
    if cycle.size == 0:
        return None
    wall = period * time_scale
    late = np.nan_to_num(np.asarray(rec["wake_lateness_us"], dtype=float) * 1e-6, nan=0.0)
    gap = np.asarray(rec["skipped"], dtype=float) * wall + late
    stopping = np.flatnonzero((np.asarray(rec["flags"]) & FLAG_STOPPING) != 0)
    stop = int(stopping[0]) if stopping.size else cycle.size - 1
    if stopping.size and stop > 0:
        stop -= 1  # the last cycle before the stop sequence
    if first_deadline is not None and stopped_at is not None:
        begun = first_deadline + cycle[stop] * wall + late[stop]
        inner = stopped_at - stopping.size * wall - begun - wall  # the stopping cycle beyond its own period
        if inner >= MIN_STALL:
            t0 = (cycle[stop] - control_start_cycle) * period + late[stop] / time_scale + period
            return Stall(float(t0), float(inner), float(begun + wall), float(begun + wall + inner))
    window = int(np.ceil(STOP_WINDOW / wall))
    hits = [i for i in range(stop, -1, -1) if gap[i] >= MIN_STALL and cycle[stop] - cycle[i] <= window]
    if not hits:
        return None
    i = hits[0]
    end = first_deadline + cycle[i] * wall + late[i] if first_deadline is not None else None
    t_end = (cycle[i] - control_start_cycle) * period + late[i] / time_scale
    length = float(gap[i])
    return Stall(float(t_end - length / time_scale), length, None if end is None else float(end - length),
                 None if end is None else float(end))


def bus_stall(rec: Mapping[str, np.ndarray], period: float, time_scale: float,
              control_start_cycle: int) -> Stall | None:
    """The run of periods right before the stop (the first row of the stop sequence, else the last row) whose SYNCs
    never came back from the bus (``sync_echo`` NaN), if it lasted :data:`MIN_STALL` or longer and an earlier SYNC
    had come back (the bus does echo); None otherwise. ``t``: the first such period's start [s, run time]."""
    echo = np.asarray(rec["sync_echo"], dtype=float)
    if echo.size == 0:
        return None
    cycle = np.asarray(rec["cycle"], dtype=float)
    stopping = np.flatnonzero((np.asarray(rec["flags"]) & FLAG_STOPPING) != 0)
    stop = int(stopping[0]) if stopping.size else echo.size
    seen = np.flatnonzero(~np.isnan(echo[:stop]))
    if not seen.size or seen[-1] == stop - 1:
        return None
    first = int(seen[-1]) + 1
    length = (cycle[stop - 1] - cycle[first] + 1) * period * time_scale
    if length < MIN_STALL:
        return None
    return Stall(float((cycle[first] - control_start_cycle) * period), float(length))


def emulator_gaps(lines: Iterable[str]) -> list[Stall]:
    """The emulator's ``loop gap`` lines as stalls on CLOCK_MONOTONIC (``t`` unknown: NaN)."""
    out = []
    for line in lines:
        m = EMULATOR_GAP.search(line)
        if m:
            length, end = float(m.group(1)) * 1e-3, float(m.group(2))
            out.append(Stall(float("nan"), length, end - length, end))
    return out


def stall_record(stall: Stall, reason: str, frozen: str = CONTROLLER_FROZEN) -> dict[str, Any]:
    """What timing.json keeps of a stall that stopped the run (``host_stall``), for :func:`explain_stop`;
    ``frozen``: what was (:data:`CONTROLLER_FROZEN`, :data:`BUS_FROZEN`)."""
    return {**asdict(stall), "reason": reason, "frozen": frozen}


def explain_stop(timing: Mapping[str, Any], emulator_lines: Iterable[str], error: str) -> str:
    """The bench's one-line reason for the controller's stop: the controller's own when it was no stall of either
    process; else the stall, naming which processes were frozen over it."""
    lines = list(emulator_lines)
    gaps = emulator_gaps(lines)
    held = timing.get("host_stall")
    if held:
        own = Stall(held["t"], held["length"], held.get("start"), held.get("end"))
        both = own.start is not None and own.end is not None and any(
            g.start is not None and g.end is not None and min(own.end, g.end) - max(own.start, g.start)
            >= 0.5 * min(own.length, g.length) for g in gaps)
        frozen = "both processes were frozen" if both else held.get("frozen", CONTROLLER_FROZEN)
        return f"{stall_message(own, frozen)} ({held['reason']})"
    stop = timing.get("stop_monotonic")
    start = timing.get("control_start_monotonic")
    if stop is None or start is None or not is_stall_stop(error):
        return error
    scale = float(timing.get("time_scale") or 1.0)
    near = [g for g in gaps if g.start is not None and g.end is not None
            and g.start <= stop + MIN_STALL and g.end >= stop - STOP_WINDOW]
    if not near:
        if LATE_ANSWERS in error:
            return f"{HOST_SLOW}; {README} ({error})"
        behind = [int(m.group(1)) for m in map(EMULATOR_LATE.search, lines) if m is not None
                  and stop - STOP_WINDOW <= float(m.group(2)) <= stop + STOP_WINDOW]
        return f"{HOST_BEHIND.format(n=max(behind))}; {README} ({error})" if behind else error
    g = max(near, key=lambda s: s.length)
    assert g.start is not None
    return f"{stall_message(Stall((g.start - start) / scale, g.length), 'the emulator was frozen')} ({error})"
