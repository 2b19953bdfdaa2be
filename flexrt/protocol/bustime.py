"""Bus time of classic CAN frames (ISO 11898-1): how long a cycle's frames hold the bus, and its load.

A data frame with an 11-bit identifier and ``n`` data bytes is 44 + 8 n bits from start-of-frame to end-of-frame,
plus 3 bits of interframe space; bit stuffing adds one bit after every five equal bits in the 34 + 8 n bits from
start-of-frame to the CRC, at most (34 + 8 n - 1) // 4 of them. With a 29-bit identifier the frame is 20 bits
longer (18 more identifier bits, SRR and IDE), 54 + 8 n of them stuffed.
"""

from __future__ import annotations

from collections.abc import Iterable


def frame_bits(dlc: int, extended: bool = False, worst_case_stuffing: bool = False) -> int:
    """Bits one data frame of ``dlc`` bytes takes on the bus, interframe space included."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {dlc}")
    header = 20 if extended else 0
    bits = 47 + header + 8 * dlc
    if worst_case_stuffing:
        bits += (34 + header + 8 * dlc - 1) // 4
    return bits


def cycle_time(dlcs: Iterable[int], bitrate: float) -> tuple[float, float]:
    """(no stuffing, worst-case stuffing) bus time [s] of one cycle's frames (11-bit ids) at ``bitrate`` [bit/s]."""
    dlcs = list(dlcs)
    best = sum(frame_bits(n) for n in dlcs) / bitrate
    worst = sum(frame_bits(n, worst_case_stuffing=True) for n in dlcs) / bitrate
    return best, worst


def cycle_load(dlcs: Iterable[int], bitrate: float, rate_hz: float) -> tuple[float, float]:
    """(no stuffing, worst case) fraction of the bus the cycle's frames take at ``rate_hz`` cycles per second."""
    best, worst = cycle_time(dlcs, bitrate)
    return best * rate_hz, worst * rate_hz
