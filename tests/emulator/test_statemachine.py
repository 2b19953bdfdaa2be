"""CiA 402 state machine of the emulated drive (pure, no bus)."""

from __future__ import annotations

import pytest

from emulator.statemachine import Command, StateMachine, decode_command
from flexrt.protocol.cia402 import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    SW_REMOTE,
    SW_VOLTAGE_ENABLED,
    DriveState,
    decode_state,
)

S = DriveState


def reach(state: DriveState, option: int = 2) -> StateMachine:
    sm = StateMachine(quick_stop_option=option)
    path = {
        S.SWITCH_ON_DISABLED: [],
        S.READY_TO_SWITCH_ON: [CW_SHUTDOWN],
        S.SWITCHED_ON: [CW_SHUTDOWN, CW_SWITCH_ON],
        S.OPERATION_ENABLED: [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION],
        S.QUICK_STOP_ACTIVE: [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION, CW_QUICK_STOP],
    }[state]
    for cw in path:
        sm.controlword(cw)
    assert sm.state is state
    return sm


@pytest.mark.parametrize(("cw", "cmd"), [
    (0x06, Command.SHUTDOWN), (0x07, Command.SWITCH_ON), (0x0F, Command.ENABLE_OPERATION),
    (0x00, Command.DISABLE_VOLTAGE), (0x02, Command.QUICK_STOP), (0x0D, Command.DISABLE_VOLTAGE),
    (0x0B, Command.QUICK_STOP), (0x0E, Command.SHUTDOWN), (0x8F, Command.ENABLE_OPERATION),
])
def test_controlword_decoding(cw: int, cmd: Command) -> None:
    assert decode_command(cw) is cmd


@pytest.mark.parametrize(("start", "cw", "end"), [
    (S.SWITCH_ON_DISABLED, CW_SHUTDOWN, S.READY_TO_SWITCH_ON),  # 2
    (S.SWITCH_ON_DISABLED, CW_SWITCH_ON, S.SWITCH_ON_DISABLED),  # not a transition
    (S.SWITCH_ON_DISABLED, CW_ENABLE_OPERATION, S.SWITCH_ON_DISABLED),
    (S.READY_TO_SWITCH_ON, CW_SWITCH_ON, S.SWITCHED_ON),  # 3
    (S.READY_TO_SWITCH_ON, CW_ENABLE_OPERATION, S.OPERATION_ENABLED),  # 3 + 4
    (S.READY_TO_SWITCH_ON, CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 7
    (S.READY_TO_SWITCH_ON, CW_QUICK_STOP, S.SWITCH_ON_DISABLED),  # 7
    (S.SWITCHED_ON, CW_ENABLE_OPERATION, S.OPERATION_ENABLED),  # 4
    (S.SWITCHED_ON, CW_SHUTDOWN, S.READY_TO_SWITCH_ON),  # 6
    (S.SWITCHED_ON, CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 10
    (S.SWITCHED_ON, CW_QUICK_STOP, S.SWITCH_ON_DISABLED),  # 10
    (S.OPERATION_ENABLED, CW_SWITCH_ON, S.SWITCHED_ON),  # 5
    (S.OPERATION_ENABLED, CW_SHUTDOWN, S.READY_TO_SWITCH_ON),  # 8
    (S.OPERATION_ENABLED, CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 9
    (S.OPERATION_ENABLED, CW_QUICK_STOP, S.QUICK_STOP_ACTIVE),  # 11
    (S.QUICK_STOP_ACTIVE, CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 12
    (S.QUICK_STOP_ACTIVE, CW_ENABLE_OPERATION, S.QUICK_STOP_ACTIVE),  # 16 needs 0x605A 5..8
    (S.QUICK_STOP_ACTIVE, CW_SHUTDOWN, S.QUICK_STOP_ACTIVE),
])
def test_transitions(start: DriveState, cw: int, end: DriveState) -> None:
    sm = reach(start)
    sm.controlword(cw)
    assert sm.state is end
    assert decode_state(sm.statusword()) is end


def test_quick_stop_completion_depends_on_option() -> None:
    sm = reach(S.QUICK_STOP_ACTIVE, option=2)
    sm.stop_complete()
    assert sm.state is S.SWITCH_ON_DISABLED  # 12
    sm = reach(S.QUICK_STOP_ACTIVE, option=6)
    sm.stop_complete()
    assert sm.state is S.QUICK_STOP_ACTIVE
    sm.controlword(CW_ENABLE_OPERATION)
    assert sm.state is S.OPERATION_ENABLED  # 16
    sm = reach(S.OPERATION_ENABLED, option=0)
    sm.quick_stop()
    assert sm.state is S.SWITCH_ON_DISABLED  # option 0: drive function disabled at once


def test_fault_reaction_then_fault_then_reset_on_rising_edge_only() -> None:
    sm = reach(S.OPERATION_ENABLED)
    sm.fault()  # 13
    assert sm.state is S.FAULT_REACTION_ACTIVE and sm.stopping
    sm.controlword(CW_FAULT_RESET)  # ignored while reacting
    assert sm.state is S.FAULT_REACTION_ACTIVE
    sm.stop_complete()  # 14
    assert sm.state is S.FAULT
    sm.controlword(CW_FAULT_RESET)  # bit 7 level was already 1: no edge
    assert sm.state is S.FAULT
    sm.controlword(CW_DISABLE_VOLTAGE)
    assert sm.state is S.FAULT
    assert sm.controlword(CW_FAULT_RESET) is True  # rising edge: 15
    assert sm.state is S.SWITCH_ON_DISABLED
    sm.fault()
    sm.stop_complete()
    assert sm.controlword(CW_FAULT_RESET) is False  # held high: does not reset twice
    assert sm.state is S.FAULT
    sm.controlword(0x00)
    sm.controlword(CW_FAULT_RESET)
    assert sm.state is S.SWITCH_ON_DISABLED


def test_abort_connection_options() -> None:
    for option, end in ((0, S.OPERATION_ENABLED), (1, S.FAULT_REACTION_ACTIVE), (2, S.SWITCH_ON_DISABLED),
                        (3, S.QUICK_STOP_ACTIVE)):
        sm = reach(S.OPERATION_ENABLED)
        sm.abort_connection(option)
        assert sm.state is end, option


def test_statusword_bits() -> None:
    expect = {
        S.SWITCH_ON_DISABLED: 0x0240, S.READY_TO_SWITCH_ON: 0x0231, S.SWITCHED_ON: 0x0233,
        S.OPERATION_ENABLED: 0x0237, S.QUICK_STOP_ACTIVE: 0x0217,
    }
    for state, sw in expect.items():
        sm = reach(state)
        assert sm.statusword() == sw, state
        assert sm.statusword() & SW_REMOTE
    sm = reach(S.OPERATION_ENABLED)
    sm.fault()
    assert sm.statusword() == 0x021F and decode_state(sm.statusword()) is S.FAULT_REACTION_ACTIVE
    sm.stop_complete()
    assert sm.statusword() == 0x0208 and not sm.statusword() & SW_VOLTAGE_ENABLED
    assert sm.statusword(warning=True) == 0x0208  # warning bit not used in Fault
    assert reach(S.SWITCHED_ON).statusword(warning=True) == 0x02B3


def test_without_main_power_switch_on_is_refused_until_the_power_returns() -> None:
    """No DC link (or STO active): transitions 3 and 3+4 are refused, the drive stays ready to switch on; the
    power back, the same commands go through."""
    sm = StateMachine(main_power=False)
    sm.controlword(CW_SHUTDOWN)
    assert sm.state is S.READY_TO_SWITCH_ON
    for cw in (CW_SWITCH_ON, CW_ENABLE_OPERATION):
        sm.controlword(cw)
        assert sm.state is S.READY_TO_SWITCH_ON and not sm.enabled
    sm.main_power = True
    sm.controlword(CW_SWITCH_ON)
    assert sm.state is S.SWITCHED_ON
    sm.controlword(CW_ENABLE_OPERATION)
    assert sm.state is S.OPERATION_ENABLED and sm.enabled
