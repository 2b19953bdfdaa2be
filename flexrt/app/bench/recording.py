"""The run folder's recorder process beside a bench: started before the processes it records, stopped after them.

:func:`start_recorder` starts ``python -m flexrt.app.bench.recording DIR [--live PORT]`` (the recorder of
:mod:`flexrt.recording.recorder` with the ``/tracking`` channel of :class:`Tracking`; its output in
``DIR/recorder.log``) and waits for its ready line; stopping it (SIGINT, :meth:`Child.stop`) makes it read the
files' last rows and finish ``run.mcap``. :func:`check_live_port` refuses a taken port in one line before anything
runs (a second ``--live`` bench on the same port, another server).
"""

from __future__ import annotations

import contextlib
import signal
import socket
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.app.supervision.processes import Child
from flexrt.config import RunConfig, load_config
from flexrt.errors import FlexrtError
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
    return [sys.executable, "-m", "flexrt.app.bench.recording", str(out_dir)] + (
        ["--live", str(live)] if live is not None else [])


def start_recorder(out_dir: Path, live: int | None, env: dict[str, str] | None,
                   echo: Callable[[str], None] | None = None, wait: bool = True) -> Child:
    """The recorder of ``out_dir``, started, and ready unless not ``wait`` (then :meth:`Child.wait_ready` with
    :data:`READY_TIMEOUT` later: it reads the files from their start, whenever it comes up); ``HilError`` if it
    does not come up."""
    child = Child("recorder", recorder_command(out_dir, live), out_dir / "recorder.log", echo)
    child.ready_line = READY
    child.start(env)
    if wait:
        child.wait_ready(READY_TIMEOUT)
    return child


def stop_recorder(recorder: Child, log: Callable[[str], None]) -> int | None:
    """Stop ``recorder`` (it reads the files' last rows, then finishes run.mcap); a line if it failed."""
    code = recorder.stop(signal.SIGINT)
    if code not in (0, None):
        log(f"recorder ended with exit code {code} (see {recorder.log_path}): run.mcap may be incomplete")
    return code


TRACKING = np.dtype([("cycle", "<i8"), ("k", "<i8"), ("t", "<f8"), ("r", "<f8"), ("y", "<f8"), ("e", "<f8")])
TRACKING_DOCS = {"cycle": "[-] the record's cycle", "k": "[-] control sample index", "t": "[s] k T",
                 "r": "[rad] link-angle reference x1d(t), started at the first sample as the bench report does",
                 "y": "[rad] link angle", "e": "[rad] tracking error r - y"}


class Tracking:
    """The ``/tracking`` channel from the records as they come: the reference of ``cfg`` at each control sample
    (shifted to the link angle of sample 0, as :func:`flexrt.app.bench.report.bench_trace` does), and the error."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.ref: Any = None

    def __call__(self, rows: np.ndarray, log_ns: np.ndarray) -> list[Any]:
        ctl = rows["k"] >= 0
        if not ctl.any():
            return []
        rows, log_ns = rows[ctl], log_ns[ctl]
        if self.ref is None:
            from flexrt.model.build import make_reference

            y0 = float(rows["y"][0]) if rows["k"][0] == 0 and np.isfinite(rows["y"][0]) else None
            self.ref = make_reference(self.cfg, y0)
        out = np.zeros(len(rows), TRACKING)
        out["cycle"], out["k"], out["y"] = rows["cycle"], rows["k"], rows["y"]
        out["t"] = rows["k"] * self.cfg.period
        out["r"] = [self.ref(t)[0] for t in out["t"].tolist()]
        out["e"] = out["r"] - out["y"]
        return [("/tracking", out, log_ns, TRACKING_DOCS, {"period": self.cfg.period,
                                                          "schema": "flexrt_msgs/msg/Tracking"})]


def tracking_of(run_dir: Path) -> Tracking | None:
    """The ``/tracking`` channel of the run whose resolved config is ``run_dir/config.yaml`` (None: none there)."""
    path = run_dir / "config.yaml"
    if not path.exists():
        return None
    try:
        return Tracking(load_config(path))
    except FlexrtError:
        return None


if __name__ == "__main__":  # the recorder process of flexrt hil and flexrt run
    from flexrt.recording.recorder import main

    sys.exit(main(derive=tracking_of))
