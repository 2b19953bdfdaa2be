"""Periodic tasks of the hub's clients (python-can-remote's ``periodic_start`` / ``periodic_stop``), on a grid.

Pure and time injected: the hub asks :meth:`PeriodicTasks.next_deadline` how long it may sleep and calls
:meth:`PeriodicTasks.due` with its monotonic clock; the frames it gets back it forwards like frames the clients
sent. Each task's frames fall on the absolute grid ``t0 + n * period`` (t0: the start request's arrival), so
lateness never accumulates into drift. After a stall the task sends once, late, for the newest grid point
passed, and counts the periods it skipped; it never catches up in a burst. A task with a ``duration`` sends for
the grid points ``t0 + n * period < t0 + duration`` (python-can's own cyclic task sends at t0 first and stops
once ``duration`` has passed), then ends by itself.

Tasks are keyed by (owner, arbitration id), as python-can-remote's server keys them by arbitration id per
client: a second start for a running id replaces that task's frame and keeps its grid (the stock server's
``modify_data``); a stop of an unknown id is ignored (the stock server would drop the connection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MIN_PERIOD = 1e-4  # [s] shortest period served (10 kHz): classic CAN carries at most ~20 k frames/s
EPS = 1e-9  # [s] slack on the duration's end, so that duration = k * period gives exactly k frames


@dataclass
class Task:
    """One periodic frame: ``frame`` is the binary CAN message as the client would send it (timestamp 0)."""

    frame: bytes
    period: float  # [s]
    t0: float  # [s] monotonic, grid origin
    end: float | None  # [s] monotonic; no frame at or after it; None: until stopped
    n: int = 0  # next grid index
    sent: int = 0
    skipped: int = 0  # grid points passed without a frame (stalls)

    @property
    def deadline(self) -> float:
        return self.t0 + self.n * self.period


class PeriodicTasks:
    """Every client's periodic tasks; ``skipped`` totals the grid points skipped over all tasks so far."""

    def __init__(self) -> None:
        self._tasks: dict[tuple[int, int], Task] = {}
        self.skipped = 0

    def __len__(self) -> int:
        return len(self._tasks)

    def start(self, owner: int, arb_id: int, frame: bytes, period: float, duration: float | None,
              now: float) -> None:
        """Start (first frame due at ``now``) or modify the task of ``owner`` for ``arb_id``.

        ``period`` [s] must be finite and >= :data:`MIN_PERIOD`, ``duration`` [s] finite and > 0 or None / 0
        (until stopped): ValueError otherwise.
        """
        if not (math.isfinite(period) and period >= MIN_PERIOD):
            raise ValueError(f"period must be at least {MIN_PERIOD} s, got {period!r}")
        if duration is not None and not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be a positive number of seconds or null, got {duration!r}")
        running = self._tasks.get((owner, arb_id))
        if running is not None:
            running.frame = frame
            return
        self._tasks[(owner, arb_id)] = Task(frame, float(period), now, now + duration - EPS if duration else None)

    def stop(self, owner: int, arb_id: int) -> bool:
        """End the task of ``owner`` for ``arb_id``; False if there was none (ended, or never started)."""
        return self._tasks.pop((owner, arb_id), None) is not None

    def drop_owner(self, owner: int) -> int:
        """End every task of ``owner`` (its client left); returns how many."""
        keys = [k for k in self._tasks if k[0] == owner]
        for k in keys:
            del self._tasks[k]
        return len(keys)

    def next_deadline(self) -> float | None:
        """The earliest monotonic time [s] a frame is due, None without tasks."""
        if not self._tasks:
            return None
        return min(t.deadline for t in self._tasks.values())

    def due(self, now: float) -> list[tuple[int, bytes]]:
        """(owner, frame) of every frame due at ``now``, earliest deadline first; advances the grids past ``now``
        (skipping, and counting, grid points already passed) and ends tasks whose duration is over."""
        ready = sorted((t.deadline, key) for key, t in self._tasks.items() if t.deadline <= now)
        out: list[tuple[int, bytes]] = []
        for deadline, key in ready:
            task = self._tasks[key]
            if task.end is not None and deadline >= task.end:
                del self._tasks[key]
                continue
            out.append((key[0], task.frame))
            task.sent += 1
            behind = math.floor((now - deadline) / task.period)  # grid points passed after this one
            task.skipped += behind
            self.skipped += behind
            task.n += behind + 1
            if task.end is not None and task.deadline >= task.end:
                del self._tasks[key]
        return out
