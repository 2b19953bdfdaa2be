"""Soft position limits on the link angle: a watchdog beside :mod:`flexrt.master.watchdogs`.

``hil.position_limits`` (low, high) [rad] is the range the arm may move in. The cycle checks each control sample's
link angle before the step runs (:meth:`flexrt.master.cycle.ControlCycle._control`), so an arm found outside the
range at enable gets no torque at all, and one that leaves it gets no further command: the stop sequence follows
(torque 0, controlword 0x06 then 0x00, NMT pre-operational), as for every watchdog stop. Like the other watchdogs it
returns a :class:`~flexrt.master.watchdogs.Stop` or None and never raises; the message is part of the contract.
"""

from __future__ import annotations

from flexrt.master.watchdogs import Stop


def position_limit(y: float, t: float, limits: tuple[float, float] | None) -> Stop | None:
    """The link angle ``y`` [rad] at control time ``t`` [s] outside ``limits`` (low, high) [rad] (None: not
    watched). A NaN angle is outside any range."""
    if limits is None or limits[0] <= y <= limits[1]:
        return None
    return Stop(f"link angle {y:+.3f} rad at t = {t:.3f} s outside hil.position_limits [{limits[0]:g}, "
                f"{limits[1]:g}] rad")
