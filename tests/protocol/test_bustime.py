"""Bus time of the cycle's frames: the figures docs/design.md quotes for the PDO layouts."""

from __future__ import annotations

import pytest

from flexrt.master import pdomap
from flexrt.protocol import codec
from flexrt.protocol.bustime import cycle_load, cycle_time, frame_bits


def test_frame_lengths_of_iso_11898() -> None:
    assert frame_bits(0) == 47 and frame_bits(8) == 111  # SYNC; a full frame
    assert frame_bits(0, worst_case_stuffing=True) == 55 and frame_bits(8, worst_case_stuffing=True) == 135
    assert frame_bits(8, extended=True) == 131
    with pytest.raises(ValueError, match="0..8 data bytes"):
        frame_bits(9)


def _cycle(layout: str) -> list[int]:
    """SYNC, the sample's TPDOs, RPDO1."""
    return [0, *(p.layout.size for p in pdomap.sample_pdos(1, layout)), codec.RPDO1.size]


@pytest.mark.parametrize(("layout", "us"), [("compact", (237, 285)), ("standard", (403, 485))])
def test_cycle_bus_time_at_1_mbit(layout: str, us: tuple[int, int]) -> None:
    best, worst = cycle_time(_cycle(layout), 1e6)
    assert (round(best * 1e6), round(worst * 1e6)) == us


def test_compact_cycle_load_at_1_khz() -> None:
    best, worst = cycle_load(_cycle("compact"), 1e6, 1000.0)
    assert (best, worst) == (pytest.approx(0.237), pytest.approx(0.285))  # docs/design.md: 24-29 %
