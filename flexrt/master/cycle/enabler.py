"""Master side of CiA 402 device control: the enabling handshake, statusword in, next controlword out (pure).

The counterpart of the drive's state machine (``emulator/statemachine.py``, transitions numbered as in CiA 402):
from Switch on disabled the master commands shutdown 0x06 (2), switch on 0x07 (3), enable operation 0x0F (4), each
once the statusword confirms the previous one. The first command is disable voltage 0x00, so a drive left in any
enabled state is first brought back to Switch on disabled (9, 10, 7). A step not confirmed within the timeout, or a
drive in Fault / Fault reaction active, ends the handshake with a :class:`~flexrt.errors.BringUpError` stop.
"""

from __future__ import annotations

from flexrt.errors import BringUpError
from flexrt.master.cycle.watchdogs import Stop
from flexrt.protocol import cia402 as c

# command -> (its name, the state that confirms it, the command after it)
STEPS = {
    c.CW_DISABLE_VOLTAGE: ("disable voltage", c.DriveState.SWITCH_ON_DISABLED, c.CW_SHUTDOWN),
    c.CW_SHUTDOWN: ("shutdown", c.DriveState.READY_TO_SWITCH_ON, c.CW_SWITCH_ON),
    c.CW_SWITCH_ON: ("switch on", c.DriveState.SWITCHED_ON, c.CW_ENABLE_OPERATION),
    c.CW_ENABLE_OPERATION: ("enable operation", c.DriveState.OPERATION_ENABLED, None),
}


class Enabler:
    """The enabling handshake of drive ``node_id``, one :meth:`update` per received statusword.

    ``timeout_cycles``: cycles a command may wait for its confirmation (more: a stop naming the step and the state
    the drive is in); ``timeout`` [s] is that time as the message states it. :attr:`controlword` is the command to
    send after each update; :attr:`enabled` turns True when Operation enabled is confirmed (then control starts and
    :attr:`controlword` stays enable operation).
    """

    def __init__(self, node_id: int, timeout_cycles: int, timeout: float) -> None:
        self.node_id = node_id
        self.timeout_cycles = timeout_cycles
        self.timeout = timeout
        self.controlword = c.CW_DISABLE_VOLTAGE
        self.enabled = False
        self._since = 0  # cycle in which the current command was first sent

    def update(self, statusword: int, cycle: int) -> Stop | None:
        """The drive's statusword of cycle ``cycle`` (cycle index since the first SYNC): moves to the next command
        if it confirms the current one; a stop if the drive is in a fault state or the step timed out."""
        state = c.decode_state(statusword)
        if state is c.DriveState.FAULT or state is c.DriveState.FAULT_REACTION_ACTIVE:
            return Stop(f"enabling: drive node {self.node_id} is in '{state.value}' (statusword 0x{statusword:04X})",
                        BringUpError)
        cw = self.controlword
        _, target, after = STEPS[cw]
        if state is target:
            if after is None:
                self.enabled = True
            else:
                self.controlword = after
                self._since = cycle
        elif cycle - self._since > self.timeout_cycles:
            seen = state.value if state is not None else "unknown"
            return Stop(f"enabling step '{self.step_name(cw)}': drive node {self.node_id} still in '{seen}' "
                        f"(statusword 0x{statusword:04X}) after {self.timeout:g} s", BringUpError)
        return None

    @staticmethod
    def step_name(controlword: int) -> str:
        """The handshake step of ``controlword`` as messages name it, e.g. ``switch on (0x07)``."""
        return f"{STEPS[controlword][0]} (0x{controlword:02X})"
