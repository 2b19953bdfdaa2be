"""The sample offsets of the loop's SYNC stamps (flexrt.master.stamps): pure arithmetic on given stamps."""

from __future__ import annotations

import math

import pytest

from flexrt.master.stamps import SampleStamps

T = 1e-3
NAN = math.nan


def test_no_stamps_is_the_grid() -> None:
    s = SampleStamps("none", T)
    assert s.offset(0, 5.0, 5.1) == 0.0 and s.offset(3, 7.0, NAN) == 0.0


def test_offsets_are_from_the_first_sample_on_the_grid() -> None:
    s = SampleStamps("sync_echo", T)
    assert s.offset(0, 10.000020, 10.000030) == 0.0  # sample 0 is the grid origin
    assert s.offset(1, 10.001000, 10.001055) == pytest.approx(25e-6, abs=1e-12)
    assert s.offset(4, 10.004000, NAN) == pytest.approx(-30e-6, abs=1e-12)  # no echo: its send stamp instead
    assert s.fallbacks == 1
    send = SampleStamps("sync_send", T)
    send.offset(0, 10.000020, 10.000030)
    assert send.offset(2, 10.002120, 10.0) == pytest.approx(100e-6, abs=1e-12) and send.fallbacks == 0


def test_a_slowed_bench_scales_its_wall_clock_stamps() -> None:
    s = SampleStamps("sync_send", T, time_scale=10.0)
    s.offset(0, 1.0, NAN)
    assert s.offset(1, 1.0105, NAN) == pytest.approx(50e-6, abs=1e-12)
