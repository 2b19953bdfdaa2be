"""The measured blocks of the results pages (``docs/results/*.md``), written by the script that measured them.

A page marks each block a script owns with a pair of comments (MyST drops them from the site)::

    <!-- measured: NAME -->
    ... the "How this was measured" note (date, commit, machine, the command) and the table ...
    <!-- /measured: NAME -->

:func:`write_block` replaces what is between them and nothing else, so the prose around a table stays the
author's and the figures stay the script's. A page without the pair is an error naming it (a block is never
appended somewhere a reader would not look).
"""

from __future__ import annotations

import datetime
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DETERMINISTIC = "any (deterministic)"


class PageError(Exception):
    """A results page that cannot take the block (missing, or without the block's markers)."""


def commit() -> str:
    """The checkout's short commit, marked when the tracked files have changes beside it (the results pages' own
    changes aside: a run of several generators writes them one after the other)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)docs/results"], cwd=ROOT, capture_output=True, text=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head or "unknown") + (" (with uncommitted changes)" if dirty else "")


def machine(load: tuple[float, float] | None = None) -> str:
    """This machine in one phrase: CPUs, architecture, OS, kernel, Python; ``load``: the 1-minute load average at
    the start and at the end of the measurement (what else ran beside it)."""
    uname = platform.uname()
    text = (f"{os.cpu_count()}-CPU {uname.machine} {_os_name()}, kernel {uname.release}, Python "
            f"{platform.python_version()}")
    if load is not None:
        text += f"; load average {load[0]:.1f} at the start, {load[1]:.1f} at the end"
    return text


def load_average() -> float:
    return os.getloadavg()[0]


def _os_name() -> str:
    try:
        info = platform.freedesktop_os_release()
    except OSError:
        return platform.system()
    return info.get("PRETTY_NAME", platform.system())


def note(command: str, machine_text: str, date: datetime.date | None = None, rev: str | None = None) -> str:
    """The "How this was measured" admonition of a block."""
    day = (date or datetime.datetime.now(datetime.timezone.utc).date()).isoformat()
    return (":::{admonition} How this was measured\n:class: note\n"
            f"**Date** {day} · **commit** `{rev or commit()}` · **machine** {machine_text}  \n"
            f"**Regenerate** `{command}`\n:::\n")


def block(table: str, command: str, machine_text: str, after: str = "") -> str:
    """A whole block: the note, the table, and ``after`` (a line the script adds under its table)."""
    return note(command, machine_text) + "\n" + table.strip() + "\n" + (f"\n{after.strip()}\n" if after else "")


def _markers(name: str) -> re.Pattern[str]:
    n = re.escape(name)
    return re.compile(rf"(<!-- measured: {n} -->\n)(.*?)(<!-- /measured: {n} -->)", re.S)


def require_block(page: Path, name: str) -> str:
    """The text of ``page``, which must hold block ``name`` once; :class:`PageError` otherwise. Scripts call it
    before they measure, so that a wrong ``--page`` fails at once rather than after minutes of measuring."""
    try:
        old = page.read_text()
    except OSError as e:
        raise PageError(f"{page}: {e.strerror or e}") from e
    found = _markers(name).findall(old)
    if len(found) != 1:
        raise PageError(f"{page}: {'no' if not found else len(found)} '<!-- measured: {name} -->' ... "
                        f"'<!-- /measured: {name} -->' pair{'s' if found else ''} (exactly one needed)")
    return old


def write_block(page: Path, name: str, text: str) -> None:
    """Replace block ``name`` of ``page`` with ``text``; :class:`PageError` if the page lacks its markers."""
    old = require_block(page, name)
    page.write_text(_markers(name).sub(lambda m: m.group(1) + "\n" + text.strip() + "\n\n" + m.group(3), old))


def command_line(script: str, argv: list[str]) -> str:
    """How the block is regenerated: this script with the arguments it ran with."""
    return " ".join(["python", script, *argv])


def say_written(page: Path, name: str) -> None:
    print(f"{page}: block '{name}' written", file=sys.stderr)


def preflight(page: Path, name: str, prog: str) -> bool:
    """Before measuring: ``page`` can take block ``name`` (:func:`require_block`); else a one-line error naming
    ``prog`` and False (the script exits 2)."""
    try:
        require_block(page, name)
    except PageError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return False
    return True


def publish(page: Path, name: str, text: str, prog: str) -> bool:
    """Write block ``name`` of ``page`` (:func:`write_block`) and say so; else a one-line error naming ``prog``
    and False (the script exits 2)."""
    try:
        write_block(page, name, text)
    except PageError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return False
    say_written(page, name)
    return True
