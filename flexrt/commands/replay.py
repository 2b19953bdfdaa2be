"""``flexrt replay RUN_DIR``: a recorded run served to the live view again, for Foxglove to watch.

Serves ``RUN_DIR/run.mcap`` on ``ws://127.0.0.1:PORT`` (Foxglove's WebSocket protocol, as ``flexrt hil --live``
does: the same channels, schemas and decimation) at real time, or ``--speed`` times faster, once or ``--loop``.
A bench and its offline simulation: two replays, two ports, two connections in Foxglove.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any

from flexrt.errors import ConfigError

PORT = 8765  # Foxglove's usual port (flexrt.recording.live.DEFAULT_PORT)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("replay", help="serve a recorded run (run.mcap) to Foxglove as if live",
                              description=__doc__)
    p.add_argument("run_dir", type=Path, help="the run folder (holding run.mcap), or an .mcap file")
    p.add_argument("--port", type=int, default=PORT, help=f"TCP port on 127.0.0.1 (default {PORT})")
    p.add_argument("--speed", type=float, default=1.0, help="times real time (default 1)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="seconds to wait after the server is up before the run starts (time to connect)")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    path: Path = args.run_dir
    if path.is_dir():
        path = path / "run.mcap"
    if not path.is_file():
        raise ConfigError(f"{args.run_dir}: no run.mcap (a run folder of flexrt hil, run, sim, identify or faults)")
    if not (args.speed > 0 and args.speed < 1e6):
        raise ConfigError(f"--speed: {args.speed:g} is not a positive factor")
    if args.wait < 0:
        raise ConfigError("--wait: must be >= 0")
    from flexrt.app.bench.recording import check_live_port  # once the input is valid (commands/__init__.py)

    check_live_port(args.port)
    from flexrt.recording import mcaprun
    from flexrt.recording.live import LiveView
    from flexrt.recording.replay import replay

    try:
        mcaprun.read_run(path)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror or e})") from None
    stop: list[int] = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, frame: stop.append(signum))
    view = LiveView(args.port, name=f"flexrt replay {path.parent.name}")
    print(f"flexrt replay: {path} on ws://127.0.0.1:{view.port} at {args.speed:g} x real time", flush=True)
    try:
        wait = args.wait
        while not stop:
            sent = replay(path, view, args.speed, stop=lambda: bool(stop), wait=wait)
            wait = 0.0
            print("flexrt replay: served " + ", ".join(f"{t} {n}" for t, n in view.sent.items()) if sent
                  else "flexrt replay: the file holds no messages", flush=True)
            if not args.loop or not sent:
                break
    finally:
        view.close()
    return 130 if stop and stop[0] == signal.SIGINT else 0
