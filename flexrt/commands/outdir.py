"""The output folder of a command, checked before anything runs, and write errors as one line.

:func:`make_out_dir` is called once everything else is checked, right before the run starts, so that a run that
never starts leaves no folder behind. It refuses a path that exists and is not a writable folder, or whose first
existing parent is not one, and then creates it (a refusal only then, e.g. on a read-only file system, is one line
too). :func:`run_folder` does the same for the length of a run, and removes the folders it created if the run
ends in an error before writing anything into them (a second bench refused by the bench lock, ...).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from flexrt.errors import OutputError


def make_out_dir(out: Path, label: str) -> Path:
    """``out``, created; OutputError ``label: ...`` (``--out`` or ``run folder``) if it cannot be."""
    try:
        if out.exists():
            if not out.is_dir():
                raise OutputError(f"{label}: {out} exists and is not a folder")
            if not os.access(out, os.W_OK | os.X_OK):
                raise OutputError(f"{label}: {out} is not writable")
            return out
        parent = out.absolute().parent
        while not parent.exists():
            parent = parent.parent
    except (OSError, ValueError) as e:
        raise OutputError(f"{label}: {out}: unusable path ({getattr(e, 'strerror', None) or e})") from None
    if not parent.is_dir():
        raise OutputError(f"{label}: cannot create {out}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{label}: cannot create {out}: {parent} is not writable")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{label}: cannot create {out} ({e.strerror or type(e).__name__})") from None
    return out


@contextlib.contextmanager
def run_folder(out: Path, label: str) -> Iterator[Path]:
    """:func:`make_out_dir` for the block; if the block raises, the folders this created and that are still empty
    are removed again (never a folder that existed, never one with a file in it)."""
    new = [p for p in (out, *out.parents) if not p.exists()]
    make_out_dir(out, label)
    try:
        yield out
    except BaseException:
        for p in new:  # the deepest first
            with contextlib.suppress(OSError):
                p.rmdir()  # only an empty folder
        raise


@contextlib.contextmanager
def writing_to(out: Path) -> Iterator[None]:
    """An OSError while the block writes the run folder becomes OutputError ``out: cannot write ...``."""
    try:
        yield
    except OSError as e:
        where = e.filename or out
        raise OutputError(f"{where}: cannot write ({e.strerror or type(e).__name__})") from None
