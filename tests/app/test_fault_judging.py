"""Judging a fault row from its records: a check on each sample's content (torque actual) is bounded in samples
that arrived, so a cycle whose sample a busy host lost is not held against it; a cycle bound stays in cycles."""

from __future__ import annotations

import numpy as np

from flexrt.app.campaign.check import Evidence, measure
from flexrt.app.campaign.rows import Expect, judge
from flexrt.master.records import FLAG_MISSED, FLAG_STOPPING, ROW

PERIOD = 1e-3


def _records(n: int, missed: tuple[int, ...], stop_at: int) -> np.ndarray:
    rec = np.zeros(n, ROW)
    rec["cycle"] = np.arange(n)
    rec["k"] = np.arange(n)
    rec["y"] = 0.0
    for c in missed:
        rec["flags"][c] |= FLAG_MISSED
    rec["flags"][stop_at:] |= FLAG_STOPPING
    rec["k"][stop_at:] = -1
    return rec


def _measured(missed: tuple[int, ...], stop_at: int) -> dict:
    ev = Evidence(_records(40, missed, stop_at), np.zeros(0), {}, {}, t0=100.0)
    m = measure(ev, 100.0 + 10.5 * PERIOD, PERIOD, 1.0, drive_alive=False)
    return {**m, "records_ok": True, "survivors": []}


def test_missed_samples_do_not_count_against_a_per_sample_bound() -> None:
    m = _measured(missed=(11, 12), stop_at=15)  # fault in cycle 10; two samples lost; stop 5 cycles, 3 samples on
    assert m["controller_stop_after"] == 5 and m["controller_stop_after_samples"] == 3
    per_sample, per_cycle = Expect("controller", 3, True, False, per_sample=True), Expect("controller", 3, True, False)
    assert judge(m, per_sample, True, "torque actual disagrees") == []
    assert judge(m, per_cycle, True, "torque actual disagrees") == ["detected at cycle 5, bound 3"]


def test_a_late_stop_still_fails_a_per_sample_bound() -> None:
    m = _measured(missed=(11,), stop_at=15)  # 4 samples arrived before the stop
    assert m["controller_stop_after_samples"] == 4
    expect = Expect("controller", 3, True, False, per_sample=True)
    assert judge(m, expect, True, "x") == ["detected after 4 samples, bound 3"]
