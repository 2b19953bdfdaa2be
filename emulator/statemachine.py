"""CiA 402 device control state machine (pure: no I/O, no time).

Transition numbers are those of CiA 402 (IEC 61800-7-201) figure "state machine":

    0/1  power on -> Not ready to switch on -> Switch on disabled
    2    Switch on disabled --shutdown--> Ready to switch on
    3    Ready to switch on --switch on--> Switched on   (3+4 with "enable operation" directly)
    4    Switched on --enable operation--> Operation enabled
    5    Operation enabled --disable operation--> Switched on
    6    Switched on --shutdown--> Ready to switch on
    7    Ready to switch on --quick stop / disable voltage--> Switch on disabled
    8    Operation enabled --shutdown--> Ready to switch on
    9    Operation enabled --disable voltage--> Switch on disabled
    10   Switched on --quick stop / disable voltage--> Switch on disabled
    11   Operation enabled --quick stop--> Quick stop active
    12   Quick stop active --stop complete (0x605A 0..4) / disable voltage--> Switch on disabled
    13   any --fault--> Fault reaction active
    14   Fault reaction active --reaction complete--> Fault
    15   Fault --fault reset (rising edge of controlword bit 7)--> Switch on disabled
    16   Quick stop active --enable operation (0x605A 5..8)--> Operation enabled

The torque side of quick stop and fault reaction (the ramp to zero) belongs to the drive's torque stage, which
calls :meth:`StateMachine.stop_complete` when the torque has reached zero.
"""

from __future__ import annotations

from enum import Enum

from flexrt.protocol.cia402 import (
    ABORT_DISABLE_VOLTAGE,
    ABORT_FAULT,
    ABORT_QUICK_STOP,
    CW_FAULT_RESET_BIT,
    STATUS_BITS,
    SW_REMOTE,
    SW_VOLTAGE_ENABLED,
    SW_WARNING,
    DriveState,
)

_VOLTAGE_ENABLED_STATES = frozenset({
    DriveState.READY_TO_SWITCH_ON,
    DriveState.SWITCHED_ON,
    DriveState.OPERATION_ENABLED,
    DriveState.QUICK_STOP_ACTIVE,
    DriveState.FAULT_REACTION_ACTIVE,
})


class Command(Enum):
    """Device control commands decoded from controlword bits 0..3 (bit 7 is handled as an edge)."""

    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"


def decode_command(controlword: int) -> Command:
    """The command of controlword bits 0..3 (CiA 402 table "device control commands")."""
    if not controlword & 0x02:
        return Command.DISABLE_VOLTAGE  # xxxx xx0x
    if not controlword & 0x04:
        return Command.QUICK_STOP  # xxxx x01x
    if not controlword & 0x01:
        return Command.SHUTDOWN  # xxxx x110
    if not controlword & 0x08:
        return Command.SWITCH_ON  # xxxx 0111 (also "disable operation")
    return Command.ENABLE_OPERATION  # xxxx 1111


class StateMachine:
    """CiA 402 state machine of one axis.

    ``quick_stop_option`` is 0x605A: 0 disable drive function, 1..4 stop then Switch on disabled,
    5..8 stop and stay in Quick stop active.
    ``main_power``: the power stage's supply is there (DC link charged, STO not active). Without it the drive
    refuses switch on - transition 3 (and 3 + 4) is not taken and it stays in Ready to switch on, as a real drive
    with its mains off does. A failure injection for tests; the drive never changes it.
    """

    def __init__(self, quick_stop_option: int = 2, main_power: bool = True) -> None:
        self.quick_stop_option = quick_stop_option
        self.main_power = main_power
        self.state = DriveState.NOT_READY
        self._last_controlword = 0
        self.power_on()

    def power_on(self) -> None:
        """Transitions 0 and 1: self test done, Switch on disabled; the controlword edge memory is cleared."""
        self.state = DriveState.SWITCH_ON_DISABLED
        self._last_controlword = 0

    @property
    def enabled(self) -> bool:
        """True in Operation enabled (the only state in which the target torque is followed)."""
        return self.state is DriveState.OPERATION_ENABLED

    @property
    def stopping(self) -> bool:
        """True while the torque is being ramped to zero (quick stop or fault reaction)."""
        return self.state in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE)

    def controlword(self, controlword: int) -> bool:
        """Apply a controlword; returns True if it carried a fault-reset rising edge (bit 7 0 -> 1)."""
        controlword &= 0xFFFF
        reset_edge = bool(controlword & CW_FAULT_RESET_BIT) and not self._last_controlword & CW_FAULT_RESET_BIT
        self._last_controlword = controlword
        state = self.state
        if state is DriveState.FAULT:
            if reset_edge:
                self.state = DriveState.SWITCH_ON_DISABLED  # 15
            return reset_edge
        if state is DriveState.FAULT_REACTION_ACTIVE:
            return reset_edge
        cmd = decode_command(controlword)
        if state is DriveState.SWITCH_ON_DISABLED:
            if cmd is Command.SHUTDOWN:
                self.state = DriveState.READY_TO_SWITCH_ON  # 2
        elif state is DriveState.READY_TO_SWITCH_ON:
            if cmd is Command.SWITCH_ON and self.main_power:
                self.state = DriveState.SWITCHED_ON  # 3
            elif cmd is Command.ENABLE_OPERATION and self.main_power:
                self.state = DriveState.OPERATION_ENABLED  # 3 + 4
            elif cmd in (Command.QUICK_STOP, Command.DISABLE_VOLTAGE):
                self.state = DriveState.SWITCH_ON_DISABLED  # 7
        elif state is DriveState.SWITCHED_ON:
            if cmd is Command.ENABLE_OPERATION:
                self.state = DriveState.OPERATION_ENABLED  # 4
            elif cmd is Command.SHUTDOWN:
                self.state = DriveState.READY_TO_SWITCH_ON  # 6
            elif cmd in (Command.QUICK_STOP, Command.DISABLE_VOLTAGE):
                self.state = DriveState.SWITCH_ON_DISABLED  # 10
        elif state is DriveState.OPERATION_ENABLED:
            if cmd is Command.SWITCH_ON:
                self.state = DriveState.SWITCHED_ON  # 5
            elif cmd is Command.SHUTDOWN:
                self.state = DriveState.READY_TO_SWITCH_ON  # 8
            elif cmd is Command.DISABLE_VOLTAGE:
                self.state = DriveState.SWITCH_ON_DISABLED  # 9
            elif cmd is Command.QUICK_STOP:
                self.quick_stop()  # 11
        elif state is DriveState.QUICK_STOP_ACTIVE:
            if cmd is Command.DISABLE_VOLTAGE:
                self.state = DriveState.SWITCH_ON_DISABLED  # 12
            elif cmd is Command.ENABLE_OPERATION and self.quick_stop_option >= 5:
                self.state = DriveState.OPERATION_ENABLED  # 16
        return reset_edge

    def quick_stop(self) -> None:
        """Quick stop request (controlword or 0x6007 reaction): 11 from Operation enabled, 7/10 from the others."""
        if self.state is DriveState.OPERATION_ENABLED:
            self.state = DriveState.QUICK_STOP_ACTIVE
            if self.quick_stop_option == 0:
                self.state = DriveState.SWITCH_ON_DISABLED  # disable drive function: no ramp
        elif self.state in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON):
            self.state = DriveState.SWITCH_ON_DISABLED

    def disable_voltage(self) -> None:
        """Disable voltage request (0x6007 = 2): 7, 9, 10, 12 to Switch on disabled."""
        if self.state in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON,
                          DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE):
            self.state = DriveState.SWITCH_ON_DISABLED

    def fault(self) -> None:
        """Transition 13: an internal fault (ignored while already reacting to or in a fault)."""
        if self.state not in (DriveState.FAULT_REACTION_ACTIVE, DriveState.FAULT):
            self.state = DriveState.FAULT_REACTION_ACTIVE

    def abort_connection(self, option: int) -> None:
        """The 0x6007 reaction to a communication loss (0 none, 1 fault, 2 disable voltage, 3 quick stop)."""
        if option == ABORT_FAULT:
            self.fault()
        elif option == ABORT_DISABLE_VOLTAGE:
            self.disable_voltage()
        elif option == ABORT_QUICK_STOP:
            self.quick_stop()

    def stop_complete(self) -> None:
        """The torque has reached zero: 12 (0x605A 1..4) or stay (5..8) in Quick stop active; 14 from fault reaction."""
        if self.state is DriveState.FAULT_REACTION_ACTIVE:
            self.state = DriveState.FAULT
        elif self.state is DriveState.QUICK_STOP_ACTIVE and self.quick_stop_option <= 4:
            self.state = DriveState.SWITCH_ON_DISABLED

    def statusword(self, warning: bool = False, extra: int = 0) -> int:
        """Statusword 0x6041: state bits, bit 4 voltage enabled, bit 7 warning, bit 9 remote, plus ``extra`` bits."""
        sw = STATUS_BITS[self.state] | SW_REMOTE | extra
        if self.state in _VOLTAGE_ENABLED_STATES:
            sw |= SW_VOLTAGE_ENABLED
        if warning and self.state is not DriveState.FAULT:
            sw |= SW_WARNING
        return sw
