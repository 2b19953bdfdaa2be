"""The drive left alone after its controller died: the bench waits for the drive's own reaction before stopping it.

A controller killed by a signal (SIGKILL, a crash) runs no stop sequence. A real drive then stays powered and its
own watchdogs end the motion: the SYNC/RPDO watchdog (``emulator.sync_timeout_periods``) fires, the 0x6007 reaction
(quick stop) ramps the torque to zero by 0x6087. The bench plays that drive, so before it stops the emulator (whose
exit switches the power stage off at once) it leaves it alone for :func:`reaction_time`: the drive's reaction then
happens, and is recorded (``plant.npz`` ``drive_*`` timeline, :mod:`flexrt.recording.plant`).
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

from flexrt.app.supervision.processes import Child
from flexrt.config import RunConfig

MARGIN = 0.1  # [s] beyond the watchdog and the ramp (the emulator's timers run every few ms)
LONGEST = 5.0  # [s] never wait longer than this


def reaction_time(cfg: RunConfig) -> float:
    """[s] for the drive's SYNC watchdog to fire and its quick stop ramp from the largest torque to end."""
    d = cfg.drive
    watchdog = cfg.emulator.sync_timeout_periods * cfg.period * cfg.hil.time_scale
    ramp = d.max_torque_permille / d.torque_slope_permille_s if d.torque_slope_permille_s > 0 else 0.0
    return min(watchdog + ramp + MARGIN, LONGEST)


def let_the_drive_react(controller: Child | None, cfg: RunConfig, log: Callable[[str], None],
                        stopped: bool = False) -> None:
    """If ``controller`` was killed by a signal: say so in one line and leave the drive alone for
    :func:`reaction_time`. Otherwise (it ended by itself, its stop sequence ran; or it still runs) return at once.
    ``stopped``: the controller had finished its stop sequence before the signal (its ``timing.json``, written
    after it, is there): said so, and no wait. Never raises: an interruption during the wait only ends it (the
    caller stops the processes next)."""
    proc = controller.proc if controller is not None else None
    code = proc.poll() if proc is not None else None
    if code is None or code >= 0:
        return
    try:
        name = signal.Signals(-code).name
    except ValueError:
        name = f"signal {-code}"
    if stopped:
        log(f"flexrt hil: the controller was killed ({name}) after its own stop sequence (its records were written)")
        return
    wait = reaction_time(cfg)
    log(f"flexrt hil: the controller was killed ({name}), no stop sequence: the drive is left to its own watchdogs "
        f"for {wait:.2f} s before the bench stops it")
    try:
        time.sleep(wait)
    except KeyboardInterrupt:  # Ctrl-C / SIGTERM (Terminated) meanwhile: the caller goes on stopping the bench now
        log("flexrt hil: interrupted while the drive was left alone; stopping it now")
