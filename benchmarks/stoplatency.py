"""How long an interruption took to reach the bus as torque 0, read off a run's bus log (candump -L).

:func:`torque_zero_after` finds the first RPDO1 of the drive (COB-ID 0x200 + node) stamped at or after ``t_signal``
[s, the log's clock: ``time.time()`` on the embedded hub and on socketcan] whose target torque is 0, and checks
that every later RPDO1 has torque 0 too (the stop sequence, not a chance zero crossing of the law's output).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flexrt.protocol import cia301
from flexrt.protocol.codec import RPDO1


@dataclass(frozen=True)
class TorqueZero:
    """The first torque-0 RPDO1 after the signal: its delay [s] after the signal, and whether every RPDO1 after
    it also had torque 0 (``held``); ``rpdos_after``: RPDO1 frames from the signal on."""

    delay: float
    held: bool
    rpdos_after: int


def rpdo1_frames(bus_log: Path, node_id: int) -> list[tuple[float, int, int]]:
    """(timestamp [s], controlword, target torque [per-mille]) of every RPDO1 to ``node_id`` in a candump -L log."""
    cob = f"{cia301.RPDO1_BASE + node_id:03X}#"
    out = []
    with open(bus_log) as fh:
        for line in fh:
            parts = line.split()
            if len(parts) < 3 or not parts[2].upper().startswith(cob):
                continue
            data = bytes.fromhex(parts[2].split("#", 1)[1])
            if len(data) != RPDO1.size:
                continue
            cw, torque = RPDO1.unpack(data)
            out.append((float(parts[0].strip("()")), cw, torque))
    return out


def torque_zero_after(bus_log: Path, node_id: int, t_signal: float) -> TorqueZero | None:
    """See the module; None if no RPDO1 with torque 0 came after ``t_signal``."""
    after = [f for f in rpdo1_frames(bus_log, node_id) if f[0] >= t_signal]
    for i, (ts, _, torque) in enumerate(after):
        if torque == 0:
            return TorqueZero(ts - t_signal, all(f[2] == 0 for f in after[i:]), len(after))
    return None
