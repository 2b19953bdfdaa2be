"""Real python-can-remote clients on a real hub process, for the bus tests."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can

ROOT = Path(__file__).resolve().parents[2]


def remote(url: str, **config: Any) -> can.BusABC:
    """python-can-remote's stock client on ``url``."""
    return can.Bus(interface="remote", channel=url, **config)


def collect(bus: can.BusABC, seconds: float) -> list[can.Message]:
    """Every frame ``bus`` receives during the next ``seconds``."""
    out: list[can.Message] = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None:
            out.append(msg)
    return out


def drain(bus: can.BusABC, quiet: float = 0.3) -> list[can.Message]:
    """Every frame ``bus`` receives until none comes for ``quiet`` seconds."""
    out: list[can.Message] = []
    while (msg := bus.recv(quiet)) is not None:
        out.append(msg)
    return out


def client_process(script: str, url: str) -> subprocess.Popen:
    """``python -c script URL`` with the repository importable; its stdout is a pipe (text)."""
    return subprocess.Popen([sys.executable, "-c", script, url], stdout=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=dict(os.environ, PYTHONPATH=str(ROOT)))
