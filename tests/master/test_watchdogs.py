"""The loop's watchdogs on their own: None on the normal path, a Stop with the user's one-line message otherwise."""

from __future__ import annotations

import math

import can

from flexrt.errors import SafetyStop
from flexrt.master.cycle import watchdogs as w
from flexrt.protocol import cia301
from flexrt.protocol.cia402 import STATUS_BITS, SW_REMOTE, DriveState


def message(stop: w.Stop | None) -> str:
    assert stop is not None and stop.error is SafetyStop and isinstance(stop.exception(), SafetyStop)
    return stop.message


def test_error_frame_always_stops() -> None:
    assert message(w.error_frame(0x20000004, b"\x00\x04")) == "CAN error frame on the bus (id 0x20000004, data 0004)"


def test_emcy_stops_unless_error_reset() -> None:
    assert w.emcy(1, cia301.EMCY_NO_ERROR, 0) is None
    assert message(w.emcy(1, cia301.EMCY_ENCODER, 0x21)) == ("EMCY from drive node 1: code 0x7305 (encoder fault), "
                                                             "error register 0x21")
    assert message(w.emcy(2, 0xFF01, 0x80)) == ("EMCY from drive node 2: code 0xFF01 (vendor specific), "
                                                "error register 0x80")


def test_nmt_state_after_operational_was_seen() -> None:
    assert w.nmt_state(1, cia301.HB_OPERATIONAL, True) is None
    assert w.nmt_state(1, cia301.HB_PRE_OPERATIONAL, False) is None  # not yet started: nothing to leave
    assert message(w.nmt_state(1, cia301.HB_STOPPED, True)) == ("drive node 1 left NMT operational "
                                                                "(heartbeat: stopped)")
    assert message(w.nmt_state(1, 0x33, True)) == "drive node 1 left NMT operational (heartbeat: 0x33)"


def test_heartbeat_loss_beyond_the_timeout_only() -> None:
    assert w.heartbeat_lost(1, 0.3, 0.3) is None
    assert w.heartbeat_lost(1, 100.0, None) is None
    assert message(w.heartbeat_lost(1, 0.30001, 0.3)) == "no heartbeat from drive node 1 for 0.3 s"


def test_consecutive_misses_from_the_limit_on() -> None:
    assert w.consecutive_misses(1, 4, 5) is None
    assert message(w.consecutive_misses(1, 5, 5)) == "no samples from drive node 1 for 5 periods"
    assert message(w.consecutive_misses(1, 20, 20, late=19, deadline_fraction=0.75)) == (
        "no samples from drive node 1 for 20 periods (19 of them brought an earlier sample's frames after its "
        "deadline, 0.75 T: the drive answers late)")


def test_drive_status_in_control() -> None:
    oe = STATUS_BITS[DriveState.OPERATION_ENABLED] | SW_REMOTE | 0x10
    assert w.drive_status(1, oe) is None
    assert message(w.drive_status(1, 0x0208)) == "drive node 1 reports a fault (statusword 0x0208)"
    assert message(w.drive_status(1, 0x029F)) == "drive node 1 reports a fault (statusword 0x029F)"
    assert message(w.drive_status(1, 0x0217)) == ("drive node 1 left operation enabled: 'quick stop active' "
                                                  "(statusword 0x0217)")
    assert message(w.drive_status(1, 0x0001)) == "drive node 1 left operation enabled: 'unknown' (statusword 0x0001)"


def test_following_error_beyond_the_limit_or_nan() -> None:
    assert w.following_error(0.05, 0.1, 0.05) is None and w.following_error(-0.05, 0.1, 0.05) is None
    assert w.following_error(10.0, 0.1, None) is None
    assert message(w.following_error(-0.0501, 0.123, 0.05)) == ("following error -0.050 rad at t = 0.123 s, beyond "
                                                                "supervision.max_following_error 0.05 rad")
    assert w.following_error(math.nan, 0.0, 0.5) is not None


def test_diverged() -> None:
    assert message(w.diverged(0.003)) == ("the controller diverged at t = 0.003 s (estimate or law output beyond "
                                          "the divergence bounds, or not finite); torque set to 0")


def test_transmit_failing_from_the_limit_on() -> None:
    enobufs = can.CanOperationError("Failed to transmit: No buffer space available [Error Code 105]")
    assert w.transmit_failing(2, 3, enobufs) is None
    assert message(w.transmit_failing(3, 3, enobufs)) == ("CAN transmit failing (3 in consecutive cycles): Failed to "
                                                          "transmit: No buffer space available [Error Code 105]")
    assert message(w.transmit_failing(3, 3, can.CanOperationError())) == ("CAN transmit failing (3 in consecutive "
                                                                          "cycles): CanOperationError")
