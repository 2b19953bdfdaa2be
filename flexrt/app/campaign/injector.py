"""The campaign's side of one bench: the faults played from outside the emulator (a foreign node, signals).

:class:`Injector` runs beside :func:`flexrt.app.bench.hil.run_hil` in the campaign process. It is the bench's
:class:`~flexrt.app.bench.hil.BenchWatcher`: run_hil tells it the bus and the emulator's and the controller's pids as
data. It waits for
the drive's brake release in ``plant.stream`` (control time 0, as for the emulator's own faults) and, at each
fault's control time:

- ``foreign_node``: a :class:`~flexrt.app.campaign.foreign.ForeignNode` on a Bus of its own on the bench's bus;
- ``signal``: the signal to the process (SIGKILL, or SIGSTOP then SIGCONT after ``resume_after``). A process
  stopped for good is ended with SIGKILL by the injector once the row's control time is over (no signal but
  SIGKILL and SIGCONT moves a stopped process; the bench's own escalation would wait 10 s for it).

:attr:`Injector.events` holds what was done, each with its CLOCK_MONOTONIC time [s]; :attr:`Injector.pids` the
processes seen (for the orphan check, :func:`flexrt.app.campaign.check.survivors`).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.app.campaign.foreign import ForeignNode, close_quietly
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig, RunConfig
from flexrt.config.faults import Fault
from flexrt.errors import FlexrtError
from flexrt.recording.stream import StreamError, read_stream

RELEASE_TIMEOUT = 60.0  # [s] for the drive's brake release after the controller started
END_MARGIN = 0.3  # [s] after the row's control time before a process stopped for good is killed
_NOTHING = [{"can_id": 0x1FFFFFFF, "can_mask": 0x1FFFFFFF, "extended": True}]  # the foreign node receives nothing


class Injector:
    """Plays the row's ``foreign_node`` and ``signal`` faults on the bench in ``out_dir``; see the module."""

    def __init__(self, faults: tuple[Fault, ...], out_dir: Path, cfg: RunConfig, duration: float,
                 say: Callable[[str], None] = print) -> None:
        self.faults = tuple(sorted((f for f in faults if f.kind in ("foreign_node", "signal")), key=lambda f: f.at))
        self.out_dir = out_dir
        self.cfg = cfg
        self.duration = duration
        self.say = say
        self.pids: dict[str, int] = {}
        self.bus: BusConfig | None = None
        self.release: float | None = None  # [s, monotonic] control time 0
        self.events: list[dict[str, Any]] = []
        self.error: str | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="campaign-injector", daemon=True)
        self._nodes: list[ForeignNode] = []

    # ------------------------------------------------------------------ what the bench tells (BenchWatcher)

    def bus_up(self, bus: BusConfig, server_pid: int | None) -> None:
        self.bus = bus
        if server_pid is not None:
            self.pids["bus"] = server_pid

    def process_up(self, name: str, pid: int) -> None:
        self.pids[name] = pid
        if name == "controller":
            self._ready.set()

    # ------------------------------------------------------------------ the thread

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        for node in self._nodes:
            node.stop()
        self._thread.join(5.0)
        for node in self._nodes:
            if not node.started:
                close_quietly(node.bus)
            if node.first_sent is not None:
                self.events.append({"kind": "foreign_node", "frame": node.spec.frame, "mono": node.first_sent,
                                    "sent": node.sent, "send_errors": node.errors})

    def _run(self) -> None:
        try:
            self._play()
        except (FlexrtError, OSError) as e:  # the bench ended under us, or the bus cannot be opened
            self.error = str(e)

    def _play(self) -> None:
        end = time.monotonic() + RELEASE_TIMEOUT
        while not self._ready.wait(0.05):
            if self._stop.is_set() or time.monotonic() > end:
                return
        nodes = [self._node(f) for f in self.faults if f.kind == "foreign_node"]  # connected before control
        self.release = self._wait_release()
        if self.release is None:
            return
        frozen: list[str] = []
        for f in self.faults:
            if not self._sleep_until(self.release + f.at):
                return
            if f.kind == "foreign_node":
                node = nodes.pop(0)
                node.start()
            else:
                self._signal(f, frozen)
        if frozen and self._sleep_until(self.release + self.duration + END_MARGIN):
            for name in frozen:
                self._kill(name, signal.SIGKILL, "ended: stopped for good")

    def _node(self, f: Fault) -> ForeignNode:
        if self.bus is None:
            raise FlexrtError("the bench did not say its bus")
        bus = open_bus(self.bus, can_filters=_NOTHING)
        d = self.cfg.drive
        node = ForeignNode(f.params, bus, d.node_id, d.rated_torque_mNm / 1000.0)  # type: ignore[arg-type]
        self._nodes.append(node)
        return node

    def _signal(self, f: Fault, frozen: list[str]) -> None:
        p: Any = f.params
        sig = signal.Signals[p.signal]
        if not self._kill(p.process, sig, f.describe()):
            return
        if sig == signal.SIGSTOP:
            if p.resume_after is None:
                frozen.append(p.process)
            elif self._sleep_until(time.monotonic() + p.resume_after):
                self._kill(p.process, signal.SIGCONT, "resumed")

    def _kill(self, name: str, sig: int, what: str) -> bool:
        pid = self.pids.get(name)
        if pid is None:
            self.error = f"no pid of the {name} to signal"
            return False
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            self.events.append({"kind": "signal", "process": name, "signal": signal.Signals(sig).name,
                                "mono": time.monotonic(), "what": "process already gone"})
            return False
        self.events.append({"kind": "signal", "process": name, "signal": signal.Signals(sig).name,
                            "mono": time.monotonic(), "what": what})
        return True

    def _wait_release(self) -> float | None:
        path = self.out_dir / "plant.stream"
        end = time.monotonic() + RELEASE_TIMEOUT
        while not self._stop.is_set() and time.monotonic() < end:
            try:
                rows = read_stream(path).rows
            except (StreamError, OSError):
                rows = None
            if rows is not None and len(rows):
                released = np.isfinite(rows["t"])
                if released.any():
                    first = int(np.argmax(released))
                    return float(rows["wall"][first] - rows["t"][first])
            self._stop.wait(0.02)
        return None

    def _sleep_until(self, when: float) -> bool:
        """Wait until monotonic ``when`` [s]; False if the injector was stopped first."""
        return not self._stop.wait(max(0.0, when - time.monotonic()))
