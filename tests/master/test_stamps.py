"""The sample offsets of the loop's SYNC stamps (flexrt.master.cycle.stamps): pure arithmetic on given stamps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexrt.master.cycle.stamps import MIN_FIT, SampleStamps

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


def test_drive_stamps_unwrap_and_fit_the_drive_clocks_rate() -> None:
    """A drive clock 50 ppm fast whose 0x1013 wraps mid-run, latching 0-100 us after SYNCs the master sends late
    by a jittered 0-60 us: past MIN_FIT samples the offsets are the true ones within a few us (a rate of 1 would
    be 50 us off per second). The drive's 0-100 us latch jitter is what limits the rate fit here."""
    rng = np.random.default_rng(1)
    n = 5000
    k = np.arange(n)
    echo = 100.0 + k * T + rng.uniform(0, 60e-6, n)  # the SYNCs on the bus [s, loop clock]
    latch = echo + rng.uniform(0, 100e-6, n)  # the drive latches later, by its own jitter
    drive_us = ((latch - 100.0) * (1 + 50e-6) * 1e6 + (1 << 32) - 2_500_000).astype(np.int64) % (1 << 32)  # wraps
    assert (np.diff(drive_us) < 0).any()
    s = SampleStamps("drive", T)
    told = np.array([s.offset(int(i), echo[i] + 20e-6, echo[i], int(drive_us[i])) for i in k])
    true = latch - latch[0] - k * T
    err = np.abs(told - true)
    assert np.percentile(err[MIN_FIT:], 99) < 10e-6  # the fit's error falls as 1 / sqrt(samples) ...
    assert np.percentile(err[n // 2:], 99) < 4e-6  # (measured: 7 us p99 from MIN_FIT on, 3.5 us at the end)
    assert s.rate == pytest.approx(1 / (1 + 50e-6), abs=2e-6)


def test_the_stamped_layout_adds_the_drives_time_stamp_in_tpdo2() -> None:
    from flexrt.master import pdomap
    from flexrt.protocol import cia301

    compact, stamped = pdomap.sample_pdos(1, "compact"), pdomap.sample_pdos(1, "compact_stamped")
    assert stamped[0] == compact[0] and len(stamped) == 2
    assert stamped[1].entries == (cia301.mapping(cia301.OD_TIME_STAMP, 0, 32),) and stamped[1].fields == (pdomap.STAMP,)
    assert stamped[1].layout is not None and stamped[1].layout.size == 4


def test_an_offset_beyond_a_period_is_not_used() -> None:
    s = SampleStamps("sync_send", T)
    s.offset(0, 1.0, NAN)
    assert s.offset(1, 1.0 + T + 0.9 * T, NAN) == pytest.approx(0.9 * T)
    assert s.offset(2, 1.0 + 2 * T + 1.5 * T, NAN) == 0.0 and s.rejected == 1
    assert s.offset(3, 1.0 + 3 * T - 2 * T, NAN) == 0.0 and s.rejected == 2
