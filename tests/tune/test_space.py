"""The search space: a trial's values land in the controller's fields, the configured design is the first trial,
and what a kind has no use for is not searched."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest

from flexrt.config import load_config
from flexrt.config.tune import TuneConfig
from flexrt.errors import ConfigError
from flexrt.tune import space


def test_apply_sets_every_searched_field_and_replaces_raw_observer_gains(root: Path) -> None:
    cfg = load_config(root / "config" / "tune-from-paper.yaml")
    params = {"k1": 10.0, "k2": 20.0, "k3": 30.0, "k4": 40.0, "kappa": 0.5, "filter.wn": 900.0,
              "torque_lowpass": 700.0, "observer.radius": 350.0, "observer.delay_aware": True,
              "observer.friction_in_model": True, "predictor": True}
    cc = space.apply(cfg, "paper_delta", params).controllers["paper_delta"]
    assert cc.k == (10.0, 20.0, 30.0, 40.0) and cc.kappa == 0.5 and cc.filter.wn == 900.0
    assert cc.torque_lowpass == 700.0 and cc.predictor and cc.observer.delay_aware
    assert cc.observer.gains is None and cc.observer.design is not None
    assert (cc.observer.design.pattern, cc.observer.design.radius) == ("butterworth", 350.0)
    assert cfg.controllers["paper_delta"].observer.gains is not None  # the loaded config is untouched


def test_the_start_point_is_the_configured_design_where_it_lies_in_the_ranges(root: Path) -> None:
    cfg = load_config(root / "config" / "default.yaml")
    cc = cfg.controllers["design_a"]
    start = space.start_point(cfg.tune, cc)
    assert start["k1"] == 53.1 and start["filter.wn"] == 800.0 and start["observer.radius"] == 400.0
    assert start["predictor"] is True
    narrow = TuneConfig(wn=(100.0, 400.0))
    assert space.start_point(narrow, cc)["filter.wn"] == pytest.approx(200.0)  # outside: the range's centre
    # the start point reproduces the controller exactly
    assert space.apply(cfg, "design_a", start).controllers["design_a"] == cc


def test_what_the_paper_design_lacks_starts_at_the_ranges_centre(root: Path) -> None:
    cfg = load_config(root / "config" / "tune-from-paper.yaml")
    cc = cfg.controllers["paper_delta"]
    start = space.start_point(cfg.tune, cc)
    assert start["observer.radius"] == pytest.approx((50.0 * 2000.0) ** 0.5)  # raw gains: no radius of its own
    assert start["torque_lowpass"] == pytest.approx((100.0 * 3000.0) ** 0.5)  # no low-pass configured
    assert start["filter.wn"] == 600.0 and start["observer.friction_in_model"] is False
    points = space.start_points(cfg.tune, cc, cfg.sensing.delay_periods)
    structures = {(p["observer.delay_aware"], p["observer.friction_in_model"], p.get("predictor")) for p in points}
    assert len(points) == len(structures) == 6 and points[0] == start
    assert all(p["observer.radius"] == start["observer.radius"] for p in points)


def test_smc_searches_no_filter_and_no_kappa(root: Path) -> None:
    cfg = load_config(root / "config" / "default.yaml")
    trial = optuna.trial.FixedTrial({"k1": 50.0, "k2": 50.0, "k3": 50.0, "k4": 50.0, "torque_lowpass": 500.0,
                                     "observer.radius": 300.0, "observer.delay_aware": True,
                                     "observer.friction_in_model": False})
    p = space.suggest(trial, cfg.tune, cfg.controllers["smc"], cfg.sensing.delay_periods)
    assert "kappa" not in p and "filter.wn" not in p and "predictor" not in p
    assert p["observer.friction_in_model"] is False


def test_a_range_with_low_not_below_high_is_refused_at_load(root: Path, tmp_path: Path) -> None:
    text = (root / "config" / "default.yaml").read_text() + "tune: {wn: [900.0, 800.0]}\n"
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ConfigError, match=r"^tune\.wn: needs low < high, got \[900, 800\]$"):
        load_config(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text((root / "config" / "default.yaml").read_text() + "tune: {wn: [3200, 4000]}\n")
    with pytest.raises(ConfigError, match=r"^tune\.wn: low end 3200 rad/s is not below the Nyquist frequency"):
        load_config(tmp_path / "d.yaml")
    (tmp_path / "e.yaml").write_text((root / "config" / "default.yaml").read_text() + "tune: {wn: [100, 4000]}\n")
    cfg = load_config(tmp_path / "e.yaml")  # a high end above Nyquist is searched up to it
    trial = optuna.trial.FixedTrial({"k1": 50.0, "k2": 50.0, "k3": 50.0, "k4": 50.0, "kappa": 0.01,
                                     "filter.wn": 3141.0, "torque_lowpass": 500.0, "observer.radius": 300.0,
                                     "observer.delay_aware": True, "observer.friction_in_model": True,
                                     "predictor": True})
    assert space.suggest(trial, cfg.tune, cfg.controllers["design_a"], 1, 3141.59)["filter.wn"] == 3141.0
