"""The master's CiA 402 enabling handshake on its own: statusword in, next controlword / done / failure out."""

from __future__ import annotations

import pytest

from flexrt.errors import BringUpError
from flexrt.master.cycle.enabler import Enabler
from flexrt.protocol import cia402 as c
from flexrt.protocol.cia402 import STATUS_BITS, DriveState

SW = {state: bits | c.SW_REMOTE for state, bits in STATUS_BITS.items()}


def test_handshake_0x00_0x06_0x07_0x0f_one_confirmation_each() -> None:
    e = Enabler(1, timeout_cycles=5, timeout=0.005)
    seen = []
    for cycle, state in enumerate((DriveState.SWITCH_ON_DISABLED, DriveState.READY_TO_SWITCH_ON,
                                   DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED)):
        assert e.update(SW[state], cycle) is None
        seen.append(e.controlword)
    assert seen == [c.CW_SHUTDOWN, c.CW_SWITCH_ON, c.CW_ENABLE_OPERATION, c.CW_ENABLE_OPERATION]
    assert e.enabled


def test_a_drive_left_enabled_is_first_disabled() -> None:
    e = Enabler(1, timeout_cycles=5, timeout=0.005)
    assert e.update(SW[DriveState.OPERATION_ENABLED], 0) is None
    assert e.controlword == c.CW_DISABLE_VOLTAGE and not e.enabled  # 0x00 until switch on disabled is seen


def test_waiting_is_fine_until_the_timeout_then_the_step_is_named() -> None:
    e = Enabler(1, timeout_cycles=3, timeout=0.003)
    e.update(SW[DriveState.SWITCH_ON_DISABLED], 0)
    e.update(SW[DriveState.READY_TO_SWITCH_ON], 1)
    assert e.controlword == c.CW_SWITCH_ON
    for cycle in (2, 3, 4):
        assert e.update(SW[DriveState.READY_TO_SWITCH_ON], cycle) is None
    stop = e.update(SW[DriveState.READY_TO_SWITCH_ON], 5)
    assert stop is not None and stop.error is BringUpError
    assert stop.message == ("enabling step 'switch on (0x07)': drive node 1 still in 'ready to switch on' "
                            "(statusword 0x0221) after 0.003 s")
    assert e.controlword == c.CW_SWITCH_ON and not e.enabled


def test_unknown_statusword_times_out_as_unknown() -> None:
    e = Enabler(3, timeout_cycles=1, timeout=2.0)
    assert e.update(0x0001, 0) is None
    stop = e.update(0x0001, 2)
    assert stop is not None and stop.message == ("enabling step 'disable voltage (0x00)': drive node 3 still in "
                                                 "'unknown' (statusword 0x0001) after 2 s")


@pytest.mark.parametrize("state", [DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE])
def test_a_fault_ends_the_handshake_at_once(state: DriveState) -> None:
    e = Enabler(1, timeout_cycles=100, timeout=0.1)
    e.update(SW[DriveState.SWITCH_ON_DISABLED], 0)
    stop = e.update(SW[state], 1)
    assert stop is not None and isinstance(stop.exception(), BringUpError)
    assert stop.message == f"enabling: drive node 1 is in '{state.value}' (statusword 0x{SW[state]:04X})"
    assert e.controlword == c.CW_SHUTDOWN  # the command is not moved on
