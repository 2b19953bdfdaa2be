"""The front and the picks, on hand-made points (pure functions of the objectives)."""

from __future__ import annotations

import pytest

from flexrt.tune.front import PickError, Point, pareto, pick


def _p(n: int, e1: float, tv: float) -> Point:
    return Point(n, {"k1": float(n)}, e1, tv, {})


POINTS = [_p(0, 1.0, 10.0), _p(1, 2.0, 5.0), _p(2, 2.5, 6.0), _p(3, 4.0, 1.0), _p(4, 3.0, 4.5), _p(5, 5.0, 1.0)]


def test_the_front_is_the_non_dominated_points_by_rms_e1() -> None:
    assert [p.number for p in pareto(POINTS)] == [0, 1, 4, 3]


def test_picks() -> None:
    front = pareto(POINTS)
    assert pick(front, "min-e1").number == 0
    assert pick(front, "max-tv", 5.0).number == 1
    assert pick(front, "max-tv", 4.5).number == 4
    # scaled to [0, 1]: (0, 1), (1/3, 4/9), (2/3, 7/18), (1, 0): nearest the ideal point is trial 1
    assert pick(front, "knee").number == 1


def test_no_point_within_the_bound_or_no_feasible_point_is_one_clear_error() -> None:
    with pytest.raises(PickError, match=r"no feasible design with TV <= 0.5 N m/s \(the smallest is 1\)"):
        pick(pareto(POINTS), "max-tv", 0.5)
    with pytest.raises(PickError, match="no feasible design in the study yet"):
        pick([], "knee")
