"""timing.json's period accounting: control rows plus the periods skipped inside control are the control periods;
an overrun while enabling or stopping is counted in ``skipped_periods_total`` only."""

from __future__ import annotations

from flexrt.master.records import CycleRecords, timing_summary


def test_skips_outside_control_are_not_control_periods() -> None:
    rec = CycleRecords(32, 1e-3)
    cycle = 0
    for _ in range(3):  # enabling
        rec.open_row(cycle)
        cycle += 1
    cycle += 2  # an overrun while enabling: the first control row carries its skips
    rec.open_row(cycle, 0, skipped=2)
    k = 1
    for skipped in (0, 0, 3, 0):  # control, one overrun of 3 periods inside it
        k += skipped
        cycle += 1 + skipped
        rec.open_row(cycle, k, skipped=skipped)
        k += 1
    rec.open_row(cycle + 3, skipped=2)  # stopping, after another overrun
    t = timing_summary(rec)
    assert t["cycles"] == 5
    assert t["skipped_periods"] == 3 and t["cycles"] + t["skipped_periods"] == k
    assert t["skipped_periods_total"] == 7
