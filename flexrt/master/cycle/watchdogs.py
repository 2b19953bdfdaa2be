"""The control loop's watchdogs: each takes what it watches and returns a :class:`Stop` (or None), never raises.

The loop keeps the first stop of a cycle pending, finishes the cycle's record row and only then raises
``stop.exception()`` (once); its stop sequence (torque 0, 0x06, 0x00, NMT pre-operational) follows. The messages are
what ``flexrt run`` / ``flexrt hil`` print and what the tests match, so they are part of the contract.

A watchdog returns None on the normal path without allocating anything (it is called every cycle).
"""

from __future__ import annotations

from dataclasses import dataclass

from flexrt.errors import FlexrtError, SafetyStop
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c


@dataclass(frozen=True)
class Stop:
    """Why a run ends: the one-line ``message`` and the :class:`~flexrt.errors.FlexrtError` it is reported as.

    ``intruder``: another node is on the loop's own COB-IDs, so the stop sequence must win against it: quick stop
    and torque 0, then NMT pre-operational at once (the drive then takes no RPDO from anyone).
    """

    message: str
    error: type[FlexrtError] = SafetyStop
    intruder: bool = False

    def exception(self) -> FlexrtError:
        return self.error(self.message)


def error_frame(can_id: int, data: bytes | bytearray) -> Stop:
    """A CAN error frame was received (bus errors, error passive, bus-off ...): always a stop."""
    return Stop(f"CAN error frame on the bus (id 0x{can_id:08X}, data {bytes(data).hex()})")


def emcy(node_id: int, code: int, error_register: int) -> Stop | None:
    """An EMCY of the drive (CiA 301): any code but 0x0000 (error reset / no error) is a stop."""
    if code == cia301.EMCY_NO_ERROR:
        return None
    name = cia301.EMCY_NAMES.get(code, "vendor specific")
    return Stop(f"EMCY from drive node {node_id}: code 0x{code:04X} ({name}), error register 0x{error_register:02X}")


def nmt_state(node_id: int, state: int, operational_seen: bool) -> Stop | None:
    """The drive's heartbeat reports NMT ``state`` (0x1017 heartbeat code, toggle bit cleared): once the drive
    was seen operational, any other state is a stop (its PDOs have ended)."""
    if state == cia301.HB_OPERATIONAL or not operational_seen:
        return None
    return Stop(f"drive node {node_id} left NMT operational (heartbeat: "
                f"{cia301.HB_STATE_NAMES.get(state, hex(state))})")


def heartbeat_lost(node_id: int, silent_for: float, timeout: float | None) -> Stop | None:
    """No drive heartbeat for ``silent_for`` [s]: a stop beyond ``timeout`` [s] (None: not watched)."""
    if timeout is None or silent_for <= timeout:
        return None
    return Stop(f"no heartbeat from drive node {node_id} for {timeout:g} s")


LATE_ANSWERS = "the drive answers late"  # what a miss stop with late frames says (app/supervision/stalls.py)


def consecutive_misses(node_id: int, count: int, limit: int, implausible: int = 0, late: int = 0,
                       deadline_fraction: float = 0.0) -> Stop | None:
    """``count`` consecutive cycles without a usable sample (``implausible`` of them off the prediction; in ``late``
    of them an earlier sample's frames arrived after its deadline, ``deadline_fraction`` of a period): a stop from
    ``limit`` (``supervision.max_missed``) on."""
    if count < limit:
        return None
    if implausible:
        return Stop(f"no usable samples from drive node {node_id} for {count} periods ({implausible} off the "
                    f"observer's prediction beyond supervision.innovation_gate: a stuck or faulty encoder, or samples "
                    f"not of this SYNC)")
    if late:
        return Stop(f"no samples from drive node {node_id} for {count} periods ({late} of them brought an earlier "
                    f"sample's frames after its deadline, {deadline_fraction:g} T: {LATE_ANSWERS})")
    return Stop(f"no samples from drive node {node_id} for {count} periods")


def drive_status(node_id: int, statusword: int) -> Stop | None:
    """During control the statusword (0x6041) must report Operation enabled: a fault bit or any other state is a
    stop (the fault bit is checked first: it names a fault even while the state bits are in transition)."""
    if statusword & c.SW_FAULT:
        return Stop(f"drive node {node_id} reports a fault (statusword 0x{statusword:04X})")
    if not c.operation_enabled(statusword):
        state = c.decode_state(statusword)
        return Stop(f"drive node {node_id} left operation enabled: "
                    f"'{state.value if state else 'unknown'}' (statusword 0x{statusword:04X})")
    return None


def following_error(error: float, t: float, limit: float | None) -> Stop | None:
    """The link's following error ``error`` = y - x1d [rad] at control time ``t`` [s] beyond ``limit`` [rad]
    (``supervision.max_following_error``; None: not watched). A NaN error is beyond any limit."""
    if limit is None or -limit <= error <= limit:
        return None
    return Stop(f"following error {error:+.3f} rad at t = {t:.3f} s, beyond supervision.max_following_error "
                f"{limit:g} rad")


def foreign_frame(what: str) -> Stop:
    """A frame on one of the loop's own COB-IDs that the loop did not send (:mod:`flexrt.master.cycle.ownframes`)."""
    return Stop(f"foreign traffic: {what}", intruder=True)


def torque_mismatch(count: int, limit: int, actual: float, expected: float, band: float) -> Stop | None:
    """The drive's torque actual (0x6077) ``actual`` [N m] off the command it should be following ``expected``
    [N m] by more than ``band`` [N m] (``supervision.torque_actual_band``) in ``count`` control cycles in a row: a stop
    from ``limit`` (``supervision.torque_actual_cycles``) on. Another node commanding the drive, or a drive limiting or
    failing to follow, both look like this."""
    if count < limit:
        return None
    return Stop(f"torque actual {actual:+.3f} N m disagrees with the command {expected:+.3f} N m by more than "
                f"supervision.torque_actual_band {band:g} N m for {count} cycles: another node commanding the drive, "
                f"or the drive not following", intruder=True)


def diverged(t: float) -> Stop:
    """The control step reported divergence at control time ``t`` [s]: its command is not sent, a stop."""
    return Stop(f"the controller diverged at t = {t:.3f} s (estimate or law output beyond the divergence bounds, "
                f"or not finite); torque set to 0")


def transmit_failing(consecutive: int, limit: int, error: BaseException) -> Stop | None:
    """Transmits failing in ``consecutive`` cycles in a row (e.g. ENOBUFS, a full SocketCAN queue): a stop from
    ``limit`` on."""
    if consecutive < limit:
        return None
    return Stop(f"CAN transmit failing ({consecutive} in consecutive cycles): {str(error) or type(error).__name__}")


def position_limit(y: float, t: float, limits: tuple[float, float] | None) -> Stop | None:
    """Soft position limits: the link angle ``y`` [rad] at control time ``t`` [s] outside ``limits`` (low, high)
    [rad] (None: not watched); a NaN angle is outside any range. The cycle checks each control sample before the step
    runs (:class:`~flexrt.master.cycle.guards.ControlGuards`), so an arm found outside the range at enable gets no
    torque at all, and one that leaves it gets no further command."""
    if limits is None or limits[0] <= y <= limits[1]:
        return None
    return Stop(f"link angle {y:+.3f} rad at t = {t:.3f} s outside supervision.position_limits [{limits[0]:g}, "
                f"{limits[1]:g}] rad")
