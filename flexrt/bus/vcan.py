"""Virtual SocketCAN (vcan) interfaces: query, create, remove.

These functions shell out to ``ip`` (iproute2) and ``modprobe``; they change the system only when run as
root on a kernel with vcan. Otherwise they raise :class:`VcanError` with a one-line message that gives the
exact commands to run (with sudo), or says the kernel has no vcan and points at ``scripts/vcan-vm``, which
runs a command inside a throwaway micro-VM that has one.
"""

from __future__ import annotations

import os
import platform
import re
import shlex
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

__all__ = ["VcanError", "vcan_down", "vcan_status", "vcan_up"]

_SYS_NET = Path("/sys/class/net")
_IFF_UP = 0x1
_IFNAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")
_VM_HINT = "run the command on vcan inside a micro-VM instead: scripts/vcan-vm -- COMMAND [ARGS...]"


class VcanError(RuntimeError):
    """A vcan interface could not be queried, created or removed; the message says what to do."""


def _check_name(channel: str) -> None:
    if not _IFNAME.fullmatch(channel):
        raise VcanError(f"bad CAN interface name {channel!r} (1-15 letters, digits, '_', '.', '-')")


def _kernel_has_vcan() -> bool:
    """True when the running kernel has vcan loaded, built in, or as a loadable module."""
    if Path("/sys/module/vcan").exists():
        return True
    moddir = Path("/lib/modules") / platform.release()
    for index in ("modules.builtin", "modules.dep"):
        try:
            text = (moddir / index).read_text(errors="replace")
        except OSError:
            continue
        if re.search(r"(^|/)vcan\.ko", text, re.MULTILINE):
            return True
    return False


def vcan_status(channel: str) -> str:
    """State of the CAN interface ``channel``.

    Returns ``"up"`` (exists and is administratively up), ``"down"`` (exists, not up), ``"missing"``
    (absent, but the kernel has vcan so :func:`vcan_up` can create it) or ``"unsupported"`` (absent, and the
    running kernel has no vcan: use ``scripts/vcan-vm``).
    """
    _check_name(channel)
    flags_path = _SYS_NET / channel / "flags"
    if flags_path.exists():
        try:
            flags = int(flags_path.read_text().strip(), 0)
        except (OSError, ValueError):
            flags = 0
        return "up" if flags & _IFF_UP else "down"
    return "missing" if _kernel_has_vcan() else "unsupported"


def _sudo_hint(commands: Sequence[str]) -> str:
    return " && ".join(f"sudo {c}" for c in commands)


def _which(name: str) -> str | None:
    """Find ``name`` on PATH or in the sbin folders (often missing from a user's PATH)."""
    return shutil.which(name) or shutil.which(name, path="/usr/local/sbin:/usr/sbin:/sbin")


def _run(argv: Sequence[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(argv), capture_output=True, text=True, check=False)


def _ip(*args: str) -> None:
    """Run ``ip ARGS``; raise VcanError with ip's own message on failure."""
    ip = _which("ip")
    if ip is None:
        raise VcanError("the 'ip' command is missing: install iproute2 (sudo apt-get install iproute2)")
    proc = _run([ip, *args])
    if proc.returncode != 0:
        err = " ".join((proc.stderr or proc.stdout).split()) or f"exit status {proc.returncode}"
        if "Unknown device type" in err or "Operation not supported" in err:
            raise VcanError(f"this kernel has no vcan ({platform.release()}: {err}); {_VM_HINT}")
        raise VcanError(f"'{shlex.join(['ip', *args])}' failed: {err}")


def _modprobe_vcan() -> None:
    """Load the vcan module if it is not loaded yet (no error if it is built in or modprobe is absent)."""
    if Path("/sys/module/vcan").exists():
        return
    modprobe = _which("modprobe")
    if modprobe is not None:
        _run([modprobe, "vcan"])


def _is_root() -> bool:
    return os.geteuid() == 0


def vcan_up(channel: str = "vcan0", txqueuelen: int | None = None) -> None:
    """Make sure the vcan interface ``channel`` exists and is up (``modprobe vcan``, ``ip link add``, ``up``).

    Does nothing if it is already up and no ``txqueuelen`` is asked for, so it needs no root then.
    ``txqueuelen`` sets the interface's transmit queue length (note: vcan's default qdisc is ``noqueue``,
    so the length alone makes sends neither block nor fail).

    Raises :class:`VcanError` when not root (the message lists the ``sudo`` commands) or when the kernel
    has no vcan (the message suggests ``scripts/vcan-vm``).
    """
    _check_name(channel)
    if txqueuelen is not None and (not isinstance(txqueuelen, int) or txqueuelen < 0):
        raise VcanError(f"txqueuelen must be a non-negative integer, not {txqueuelen!r}")
    status = vcan_status(channel)
    if status == "up" and txqueuelen is None:
        return
    if status == "unsupported":
        raise VcanError(f"this kernel ({platform.release()}) has no vcan support; {_VM_HINT}")

    steps: list[list[str]] = []
    if status == "missing":
        steps.append(["link", "add", "dev", channel, "type", "vcan"])
    if txqueuelen is not None:
        steps.append(["link", "set", "dev", channel, "txqueuelen", str(txqueuelen)])
    steps.append(["link", "set", "up", channel])

    if not _is_root():
        commands = ["modprobe vcan"] if status == "missing" else []
        commands += [shlex.join(["ip", *step]) for step in steps]
        verb = "creating" if status == "missing" else "configuring"
        raise VcanError(f"{verb} {channel} needs root; run: {_sudo_hint(commands)}")

    if status == "missing":
        _modprobe_vcan()
    for step in steps:
        _ip(*step)


def vcan_down(channel: str = "vcan0") -> None:
    """Remove the vcan interface ``channel`` (``ip link delete``); nothing to do if it does not exist.

    Raises :class:`VcanError` when not root (the message gives the ``sudo`` command) or when ``ip`` fails.
    """
    _check_name(channel)
    if vcan_status(channel) in ("missing", "unsupported"):
        return
    if not _is_root():
        raise VcanError(f"removing {channel} needs root; run: sudo ip link delete dev {channel}")
    _ip("link", "delete", "dev", channel)
