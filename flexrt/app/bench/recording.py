"""The run folder's recorder process beside a bench: started before the processes it records, stopped after them.

:func:`start_recorder` starts ``python -m flexrt.recording.recorder DIR [--live PORT]`` (its output in
``DIR/recorder.log``) and waits for its ready line; stopping it (SIGINT, :meth:`Child.stop`) makes it read the
files' last rows and finish ``run.mcap``. :func:`check_live_port` refuses a taken port in one line before anything
runs (a second ``--live`` bench on the same port, another server).
"""

from __future__ import annotations

import contextlib
import socket
import sys
from collections.abc import Callable
from pathlib import Path

from flexrt.app.supervision.processes import Child
from flexrt.recording.live import HOST, LiveViewError
from flexrt.recording.recorder import READY

READY_TIMEOUT = 30.0  # [s] for the recorder to open its file (and its server)


def check_live_port(port: int) -> None:
    """``LiveViewError`` (one line, exit 2) if ``HOST:port`` cannot be served: something listens there (a connect
    gets through: with SO_REUSEADDR on both sides Linux may even let a second bind and listen through while the
    first server has clients), or it cannot be bound."""
    if not 0 < port < 65536:
        raise LiveViewError(f"--live: port {port} is not a TCP port (1-65535)")
    taken = f"--live: {HOST}:{port} is taken"
    hint = "another live bench or server is on it: pick another port (--live PORT)"
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.settimeout(1.0)
        if s.connect_ex((HOST, port)) == 0:
            raise LiveViewError(f"{taken} ({hint})")
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((HOST, port))
            s.listen(1)
        except OSError as e:
            raise LiveViewError(f"{taken} ({e.strerror or e}; {hint})") from e


def recorder_command(out_dir: Path, live: int | None) -> list[str]:
    return [sys.executable, "-m", "flexrt.recording.recorder", str(out_dir)] + (
        ["--live", str(live)] if live is not None else [])


def start_recorder(out_dir: Path, live: int | None, env: dict[str, str] | None,
                   echo: Callable[[str], None] | None = None) -> Child:
    """The recorder of ``out_dir``, started and ready (``HilError`` if it does not come up)."""
    child = Child("recorder", recorder_command(out_dir, live), out_dir / "recorder.log", echo)
    child.ready_line = READY
    child.start(env)
    child.wait_ready(READY_TIMEOUT)
    return child
