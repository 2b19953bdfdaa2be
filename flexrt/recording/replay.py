"""A recorded run served to the live view again: ``run.mcap``'s messages, paced at real time or a multiple of it.

:func:`replay` reads a run's MCAP (:func:`flexrt.recording.mcaprun.read_run`), and hands its rows to a
:class:`~flexrt.recording.live.LiveView` in steps of :data:`STEP` of recorded time, each when the wall clock has
reached it (``speed`` times faster), with their recorded log times, schemas and the live view's decimation: what
Foxglove shows is what it showed live. A bench's folder and its offline simulation's (``flexrt sim``) replay side
by side on two ports.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flexrt.recording import mcaprun
from flexrt.recording.live import LiveView

STEP = 0.05  # [s] of recorded time handed over at once


def replay(path: Path, view: LiveView, speed: float = 1.0, stop: Callable[[], bool] = lambda: False,
           sleep: Callable[[float], None] = time.sleep, wait: float = 0.0) -> dict[str, int]:
    """Serve ``path`` once through ``view`` at ``speed`` x real time, after its channels were advertised for
    ``wait`` [s] (clients connect and subscribe meanwhile); the rows handed over per topic."""
    run = mcaprun.read_run(path)
    topics = [t for t in run.rows if len(run.rows[t]) and view.serves(t)]
    if not topics:
        return {}
    for t in topics:
        view.channel(t, run.rows[t].dtype, {}, run.schemas.get(t))
    end_wait = time.monotonic() + wait
    while time.monotonic() < end_wait and not stop():
        sleep(min(0.05, max(0.0, end_wait - time.monotonic())))
    start = min(int(run.log_ns[t].min()) for t in topics)
    end = max(int(run.log_ns[t].max()) for t in topics)
    order = {t: np.argsort(run.log_ns[t], kind="stable") for t in topics}
    pos = dict.fromkeys(topics, 0)
    sent = dict.fromkeys(topics, 0)
    began = time.monotonic()
    step = int(STEP * 1e9)
    for edge in range(start + step, end + 2 * step, step):
        if stop():
            break
        due = began + (edge - start) / 1e9 / speed
        sleep(max(0.0, due - time.monotonic()))
        for t in topics:
            ns = run.log_ns[t][order[t]]
            j = int(np.searchsorted(ns, edge, side="left"))
            i = pos[t]
            if j > i:
                idx = order[t][i:j]
                meta = run.channel_meta.get(t, {})
                view.publish(t, run.rows[t][idx], run.log_ns[t][idx], {}, float(meta.get("period", 0.001)),
                             run.schemas.get(t))
                sent[t] += j - i
                pos[t] = j
    return sent
