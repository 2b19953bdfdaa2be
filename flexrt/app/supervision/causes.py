"""What ended a run, named by its cause: a lost bus, a host stall; and clean-ups that never raise.

- A bus that fails under the loop (the loopback hub killed, the interface gone) is first seen by a watchdog
  (failing transmits, missed samples, heartbeat loss) or as an OSError from the bus. :func:`name_the_cause` then
  opens a fresh connection to the bus: if that fails too, the run's error is a :class:`~flexrt.errors.BusError`
  (exit 5) ``CAN bus lost during the run (<why>); the loop stopped on: <what the loop saw>``.
- A watchdog stop of the lost-communication kind right after a gap in the controller's scheduling, or (on the
  ``remote`` interface) after periods whose own SYNCs the bus server never echoed, is reported as that host stall
  (:mod:`flexrt.app.supervision.stalls`).
"""

from __future__ import annotations

import contextlib
from typing import Any

from flexrt.app.supervision.claims import BenchBusy
from flexrt.app.supervision.stalls import (
    BUS_FROZEN,
    CONTROLLER_FROZEN,
    bus_stall,
    controller_stall,
    is_stall_stop,
    stall_message,
    stall_record,
)
from flexrt.bus.resolve import ResolvedBus, open_bus
from flexrt.config import RunConfig
from flexrt.errors import BusError, ConfigError, SafetyStop
from flexrt.master.cycle.loop import ControlLoop


def name_the_cause(cfg: RunConfig, loop: ControlLoop | None, error: BaseException | None,
                   first_deadline: float | None, gone: str | None, stopped_at: float | None = None,
                   hub: bool = False) -> tuple[BaseException | None, dict[str, Any]]:
    """The run's error named by its cause (see the module), and the stop's times for timing.json: CLOCK_MONOTONIC
    of cycle 0 (``first_deadline_monotonic``), of control start and of the stop, and the ``host_stall``.
    ``gone``: :func:`bus_gone` right after the error, while the run's bus (and a hub it started) still stood;
    ``stopped_at``: CLOCK_MONOTONIC when the error left the loop (after its stop sequence); ``hub``: the bus is a
    server process (the ``remote`` interface), whose own stall the SYNC echoes show."""
    if gone is not None and error is not None:
        error = BusError(f"CAN bus lost during the run: {one_line(error)} (reopening it: {gone})")
    if loop is None or first_deadline is None:
        return error, {}
    rec = loop.records
    wall = cfg.period * cfg.hil.time_scale
    n = rec.n
    start = rec.control_start_cycle if rec.control_start_cycle is not None else 0
    stops: dict[str, Any] = {"first_deadline_monotonic": first_deadline, "time_scale": cfg.hil.time_scale,
                             "control_start_monotonic": first_deadline + start * wall,
                             "stop_monotonic": first_deadline + int(rec.cycle[n - 1]) * wall if n else None}
    if isinstance(error, SafetyStop) and is_stall_stop(str(error)):
        arrays = {k: v[:n] for k, v in rec.arrays().items()}
        stall = controller_stall(arrays, cfg.period, cfg.hil.time_scale, start, first_deadline, stopped_at)
        frozen = CONTROLLER_FROZEN
        if stall is None and hub:
            stall, frozen = bus_stall(arrays, cfg.period, cfg.hil.time_scale, start), BUS_FROZEN
        if stall is not None:
            stops["host_stall"] = stall_record(stall, one_line(error), frozen)
            return SafetyStop(f"{stall_message(stall, frozen)} ({one_line(error)})"), stops
    return error, stops


def bus_gone(resolved: ResolvedBus | None, error: BaseException) -> str | None:
    """Why a fresh connection to the run's bus fails now (None: it opens, or ``error`` is an interruption or a
    refused claim, which say nothing about the bus): the hub has gone, the interface too."""
    if resolved is None or isinstance(error, (KeyboardInterrupt, BenchBusy, ConfigError)):
        return None
    try:
        close_bus(open_bus(resolved.config))
    except BusError as e:
        return str(e).split(": ", 1)[-1]
    return None


def collect_failures(failed: list[BaseException]) -> Any:
    """An ExitStack exit callback that keeps the exception in flight in ``failed`` and suppresses it."""
    def exit_(exc_type: Any, exc: BaseException | None, tb: Any) -> bool:
        if exc is None:
            return False
        failed.append(exc)
        return True
    return exit_


def close_bus(bus: Any) -> None:
    """``bus.shutdown()`` that never raises: a remote bus whose server is gone fails to close. python-can's own
    ``BusABC.shutdown`` then marks it shut down (no second attempt, and no warning, when it is collected)."""
    import can

    try:
        bus.shutdown()
    except Exception:  # noqa: BLE001
        with contextlib.suppress(Exception):
            can.BusABC.shutdown(bus)


def one_line(e: BaseException | None) -> str:
    if e is None:
        return ""
    if isinstance(e, KeyboardInterrupt):
        return "interrupted"
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__
