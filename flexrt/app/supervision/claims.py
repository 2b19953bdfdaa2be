"""The bench lock and the bus lock: a second bench, or a second master on one bus, refuses in one line.

- **bench** (``flexrt hil`` with ``realtime.enabled``): one real-time bench per machine. It sets the machine's PM QoS,
  pins processes to CPUs and runs them under SCHED_FIFO; two at once starve each other (the first died when the
  second started) and the second's clean-up puts back the first's PM QoS setting as if it were the machine's.
- **bus** (``flexrt run``, and ``flexrt hil`` for its bus): one master per bus channel (interface and channel).
  The controller that a bench starts runs under its bench's claim: a bus claim held by the parent process is
  taken as its own. Process-local interfaces (python-can ``virtual``) are not claimed.

Both are :mod:`flexrt.rt.lock` claims (``flock``, released by the kernel when the holder dies, SIGKILL included).
A refusal is :class:`BenchBusy`: exit code 2, one line naming the pid of the running one; nothing is written.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

from flexrt.config import BusConfig
from flexrt.errors import FlexrtError
from flexrt.rt.lock import Claim, Claimed, acquire

BENCH = "bench"
LOCAL_INTERFACES = frozenset({"virtual"})  # python-can buses that exist inside one process only


class BenchBusy(FlexrtError):
    """Another bench or another master holds the claim; nothing was started or written."""

    exit_code = 2


def bus_claim_name(bus: BusConfig) -> str:
    return f"bus-{bus.interface}-{bus.channel}"


@contextlib.contextmanager
def bench_claim() -> Iterator[Claim]:
    """The machine's real-time bench claim for the block, or :class:`BenchBusy`."""
    try:
        held = acquire(BENCH)
    except Claimed as e:
        raise BenchBusy(f"another bench is running on this machine (pid {_pid(e.holder)}); one real-time bench at "
                        f"a time (lock {e.path})") from None
    try:
        yield held
    finally:
        held.release()


@contextlib.contextmanager
def bus_claim(bus: BusConfig) -> Iterator[Claim | None]:
    """The bus channel's claim for the block (None: not claimed, see the module), or :class:`BenchBusy`."""
    if bus.interface in LOCAL_INTERFACES:
        yield None
        return
    try:
        held: Claim | None = acquire(bus_claim_name(bus))
    except Claimed as e:
        if e.holder is None or e.holder != os.getppid():
            where = f"{bus.interface}:{bus.channel}" if bus.channel is not None else bus.interface
            raise BenchBusy(f"bus {where} is in use by another flexrt master (pid {_pid(e.holder)}); one master "
                            f"per bus (lock {e.path})") from None
        held = None  # the bench that started this controller holds it
    try:
        yield held
    finally:
        if held is not None:
            held.release()


def _pid(pid: int | None) -> str:
    return str(pid) if pid is not None else "unknown"
