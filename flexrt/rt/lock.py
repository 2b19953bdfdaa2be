"""Named exclusive claims between processes: ``flock`` on a lock file that holds the holder's pid.

:func:`claim` takes ``<dir>/flexrt-<name>.lock`` (``dir``: ``$XDG_RUNTIME_DIR`` if set, else the system's temporary
folder) with ``flock(LOCK_EX | LOCK_NB)`` and writes its pid into it; :class:`Claimed` is raised with the holder's
pid if another process has it. The kernel drops a ``flock`` when the last descriptor of its open file goes, so a
holder killed by SIGKILL leaves no stale claim (its file stays, and is reused). A release removes the file, so that
claims on one-off names (a bus channel on an ephemeral port) do not pile up; :func:`acquire` therefore checks, once
it holds the lock, that the path still names the file it locked, and starts again if a release removed it in
between. The descriptor is close-on-exec: child processes do not inherit the claim.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path


class Claimed(Exception):
    """The claim ``name`` is held by another process (``holder``: its pid, None if it could not be read)."""

    def __init__(self, name: str, path: Path, holder: int | None) -> None:
        super().__init__(f"{name} held by pid {holder}")
        self.name, self.path, self.holder = name, path, holder


@dataclass
class Claim:
    """A held claim; :meth:`release` (or leaving :func:`claim`'s block) gives it up."""

    name: str
    path: Path
    fd: int

    def release(self) -> None:
        """Remove the lock file (while still holding it), then drop the lock; idempotent."""
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                if os.stat(self.path).st_ino == os.fstat(self.fd).st_ino:
                    os.unlink(self.path)
            os.close(self.fd)
            self.fd = -1


def lock_dir() -> Path:
    """Where the lock files are: ``$XDG_RUNTIME_DIR`` (per user, tmpfs) or the temporary folder."""
    return Path(os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir())


def lock_path(name: str, directory: Path | None = None) -> Path:
    """The lock file of ``name``; characters other than letters, digits, ``.``, ``_`` and ``-`` become ``_``."""
    return (directory or lock_dir()) / f"flexrt-{re.sub(r'[^A-Za-z0-9._-]', '_', name)}.lock"


def holder_of(path: Path) -> int | None:
    """The pid written in a lock file, None if absent or unreadable."""
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def acquire(name: str, directory: Path | None = None) -> Claim:
    """Take the claim ``name`` now or raise :class:`Claimed`; OSError if the lock file cannot be opened."""
    path = lock_path(name, directory)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            try:
                current: int | None = os.stat(path).st_ino
            except FileNotFoundError:
                current = None
            if current != os.fstat(fd).st_ino:  # released and removed between our open and our lock: again
                os.close(fd)
                continue
        except BlockingIOError:
            os.close(fd)
            raise Claimed(name, path, holder_of(path)) from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        return Claim(name, path, fd)


@contextlib.contextmanager
def claim(name: str, directory: Path | None = None) -> Iterator[Claim]:
    """:func:`acquire` for the block, released on the way out."""
    held = acquire(name, directory)
    try:
        yield held
    finally:
        held.release()
