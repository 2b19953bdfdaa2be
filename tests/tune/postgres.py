"""A real PostgreSQL server for a test: Debian's ``postgresql`` binaries, a fresh cluster in a temporary folder,
run by an unprivileged user (``nobody`` through ``runuser`` when the tests run as root: PostgreSQL refuses to run
as root), listening on 127.0.0.1 on a free port, trust authentication, stopped and removed afterwards.

:func:`start` raises :class:`Unavailable` with the reason when no server can be started here (binaries missing,
no unprivileged user, initdb or the server failing); the test then skips with that reason and never fakes one.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

USER = "nobody"


class Unavailable(Exception):
    """No PostgreSQL server can be started on this machine; the message says why."""


def _bindir() -> Path:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"))
    if not found:
        raise Unavailable("no PostgreSQL server binaries (/usr/lib/postgresql/*/bin/pg_ctl): as root, "
                          "scripts/install-test-deps installs Debian's postgresql package")
    return Path(found[-1]).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _as_user(cmd: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return cmd
    if shutil.which("runuser") is None:
        raise Unavailable("running as root without runuser: cannot start PostgreSQL as an unprivileged user")
    try:
        pwd.getpwnam(USER)
    except KeyError:
        raise Unavailable(f"running as root and no user {USER!r} to run PostgreSQL as") from None
    return ["runuser", "-u", USER, "--", *cmd]


def _run(cmd: list[str], what: str) -> None:
    r = subprocess.run(_as_user(cmd), capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        lines = (r.stderr or r.stdout).strip().splitlines()
        raise Unavailable(f"{what} failed: {lines[-1] if lines else r.returncode}")


@contextmanager
def start() -> Iterator[str]:
    """A running server for the block; yields its SQLAlchemy URL (``postgresql://flexrt@127.0.0.1:PORT/postgres``)."""
    bindir = _bindir()
    base = Path(tempfile.mkdtemp(prefix="flexrt-pg-"))
    data = base / "data"
    try:
        if os.geteuid() == 0:
            uid = pwd.getpwnam(USER).pw_uid if shutil.which("runuser") else 0
            os.chown(base, uid, -1)
        _run([str(bindir / "initdb"), "-D", str(data), "-U", "flexrt", "--auth=trust", "-E", "UTF8",
              "--no-sync"], "initdb")
        port = _free_port()
        opts = f"-c listen_addresses=127.0.0.1 -c port={port} -c unix_socket_directories={base} -c fsync=off"
        _run([str(bindir / "pg_ctl"), "-D", str(data), "-l", str(base / "server.log"), "-o", opts, "-w", "-t", "60",
              "start"], "pg_ctl start")
        try:
            _wait_ready(port)
            yield f"postgresql://flexrt@127.0.0.1:{port}/postgres"
        finally:
            subprocess.run(_as_user([str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"]),
                           capture_output=True, timeout=120)
    finally:
        shutil.rmtree(base, ignore_errors=True)


def _wait_ready(port: int, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                return
        except OSError:
            time.sleep(0.2)
    raise Unavailable(f"the server did not accept connections on 127.0.0.1:{port} within {timeout:g} s")
