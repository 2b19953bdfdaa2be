"""A drive found in Fault at bring-up: why (0x603F, 0x1001, the 0x1003 error history), and the opt-in fault reset.

:func:`fault_report` decodes what the drive says about its fault into one line: the error code 0x603F and the error
register 0x1001 where the drive has them, and its error history 0x1003 (newest first: CiA 301's code in the low
16 bits, each named by :func:`flexrt.protocol.cia301.emcy_name`). :func:`clear_fault` reads the statusword and,
for a drive in Fault (or in Fault reaction active, awaited until Fault), either stops bring-up with that line or,
with ``drive.fault_reset``, sends the fault-reset edge over SDO (controlword 0x00 then 0x80 then 0x00) and waits
until the drive has left Fault.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from flexrt.master.bringup.sdoaccess import DriveSdo
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c

POLL = 0.01  # [s] between statusword reads while waiting for a state
MAX_HISTORY = 8  # entries of 0x1003 read at most (newest first)
FAULT_STATES = (c.DriveState.FAULT, c.DriveState.FAULT_REACTION_ACTIVE)


def describe_code(code: int) -> str:
    """``0x8130 heartbeat loss``."""
    return f"0x{code:04X} {cia301.emcy_name(code)}"


def fault_report(sdo: DriveSdo) -> str:
    """One line on the drive's fault from 0x603F, 0x1001 and 0x1003 (each only where the drive has it)."""
    name = "read the fault"
    parts = []
    if sdo.find(name, c.OD_ERROR_CODE) is not None:
        parts.append(f"error code {describe_code(sdo.read(name, c.OD_ERROR_CODE))}")
    else:
        parts.append("no error code object 0x603F")
    if sdo.find(name, cia301.OD_ERROR_REGISTER) is not None:
        parts.append(f"error register 0x{sdo.read(name, cia301.OD_ERROR_REGISTER):02X}")
    history = error_history(sdo)
    if history is None:
        parts.append("no error history 0x1003")
    else:
        parts.append("error history " + (", ".join(describe_code(e & 0xFFFF) for e in history) if history
                                         else "empty"))
    return "; ".join(parts)


def error_history(sdo: DriveSdo) -> list[int] | None:
    """The raw 0x1003 entries, newest first (at most :data:`MAX_HISTORY`); None if the drive has no 0x1003."""
    name = "read 0x1003 error history"
    if sdo.find(name, cia301.OD_ERROR_HISTORY, 0) is None:
        return None
    count = min(sdo.read(name, cia301.OD_ERROR_HISTORY, 0), MAX_HISTORY)
    return [sdo.read(name, cia301.OD_ERROR_HISTORY, n) for n in range(1, count + 1)
            if sdo.find(name, cia301.OD_ERROR_HISTORY, n) is not None]


def state(sdo: DriveSdo) -> tuple[int, c.DriveState | None]:
    sw = sdo.read("read 0x6041 statusword", c.OD_STATUSWORD, 0, "statusword",
                  "a CiA 402 drive in cyclic synchronous torque needs it")
    return sw, c.decode_state(sw)


def wait_state(sdo: DriveSdo, done: Callable[[c.DriveState | None], bool], timeout: float) -> c.DriveState | None:
    """Poll the statusword until ``done(state)`` or ``timeout`` [s]; the last state."""
    end = time.monotonic() + timeout
    while True:
        _, now = state(sdo)
        if done(now) or time.monotonic() >= end:
            return now
        time.sleep(POLL)


def clear_fault(sdo: DriveSdo, reset: bool, timeout: float, dry: bool = False) -> str | None:
    """Nothing if the drive is not in Fault; else a fault reset (``reset``) or a one-line BringUpError.

    Returns a note on a fault that was reset. ``timeout`` [s] bounds each wait (reaction to Fault, Fault left).
    ``dry`` (``flexrt run --dry-run``): a reset is not undone, so it is not made, only noted.
    """
    sw, now = state(sdo)
    if now not in FAULT_STATES:
        return None
    if now is c.DriveState.FAULT_REACTION_ACTIVE:
        now = wait_state(sdo, lambda s: s is not c.DriveState.FAULT_REACTION_ACTIVE, timeout)
    why = fault_report(sdo)
    if not reset:
        raise sdo.fail("drive state", f"the drive is in Fault (statusword 0x{sw:04X}; {why}): remove the cause, "
                       "then set drive.fault_reset: true (or reset the fault with the drive's tool)")
    if dry:
        return f"the drive is in Fault ({why}): a run resets it (drive.fault_reset), the dry run did not"
    name = "fault reset 0x6040"
    for cw in (c.CW_DISABLE_VOLTAGE, c.CW_FAULT_RESET):  # a rising edge of bit 7
        sdo.write(name, c.OD_CONTROLWORD, 0, cw, "controlword")
    now = wait_state(sdo, lambda s: s not in FAULT_STATES, timeout)
    sdo.write(name, c.OD_CONTROLWORD, 0, c.CW_DISABLE_VOLTAGE, "controlword")
    if now in FAULT_STATES:
        raise sdo.fail("fault reset", f"the drive stays in Fault {timeout:g} s after a fault reset "
                       f"({fault_report(sdo)}; before: {why}): remove the cause of the fault")
    return f"the drive was in Fault ({why}): fault reset, now {now.value if now else 'unknown state'}"
