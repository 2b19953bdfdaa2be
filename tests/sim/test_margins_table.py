"""Key rows of the margins issue's table, reproduced by benchmarks/margins_table.py's own functions: the P15
margins of designs A and E, and flexrt sim's unstable verdict on the departures that break them (or do not)."""

from __future__ import annotations

import math

import pytest

from benchmarks import margins_table as mt
from flexrt.config import RunConfig, load_config


@pytest.fixture(scope="module")
def cfg(root) -> RunConfig:
    return load_config(root / "config" / "default.yaml")


@pytest.mark.parametrize(("name", "upper", "delay"), [("design_a", 1.175, 4.97), ("design_e", 1.09, 1.48)])
def test_the_p15_margins_are_the_issues(cfg, name, upper, delay) -> None:
    lin = mt.linear_figures(cfg, name)["true"]
    assert lin["stable"]
    assert lin["gain"][1] == pytest.approx(upper, rel=0.02)
    assert lin["gain_db"][1] == pytest.approx(20 * math.log10(upper), abs=0.2)
    assert lin["delay_margin"] == pytest.approx(delay, rel=0.02)


@pytest.mark.parametrize(("name", "key", "unstable"), [
    ("design_e", "benchmark", False),
    ("design_e", "delay2", True),  # 1.48 periods of delay margin: a limit cycle at the clamp
    ("design_e", "gain1.3", True),  # x1.09 upper margin
    ("design_a", "gain1.3", True),  # x1.176
    ("design_a", "delay2", False),  # 4.97 periods
])
def test_the_simulated_verdicts_follow_the_margins(cfg, name, key, unstable) -> None:
    f = mt.variant_figures(cfg, name, key)
    assert f["unstable"] is unstable, f
    assert not f["diverged"]  # bounded: only the unstable verdict tells these apart
    if unstable:
        assert f["clamp_share"] > 0.2 and "torque at the clamp" in f["unstable_reason"]
    else:
        assert f["unstable_reason"] is None and f["rms_e1"] < 0.01


def test_the_simulated_limit_scans_out_and_bisects(cfg, monkeypatch) -> None:
    """The scan on a stand-in verdict (unstable beyond a gain of 1.7, below 0.4, beyond a delay of 5.2 periods):
    each limit to the bisection's tolerance; a design unstable as designed has none."""
    edges = {"torque_gain": (0.4, 1.7), "delay_periods": (0.0, 5.2)}

    def fake(c: RunConfig, name: str) -> bool:
        g, d = c.plant.torque_gain, c.plant.delay_periods
        return not (edges["torque_gain"][0] <= g <= edges["torque_gain"][1]) or (d is not None and d > 5.2)

    monkeypatch.setattr(mt, "is_unstable", fake)
    assert mt.simulated_limit(cfg, "smc", "gain_up") == pytest.approx(1.7, rel=mt.LIMIT_TOL)
    assert mt.simulated_limit(cfg, "smc", "gain_down") == pytest.approx(0.4, rel=mt.LIMIT_TOL)
    assert mt.simulated_limit(cfg, "smc", "delay") == pytest.approx(5.2, rel=mt.LIMIT_TOL)
    edges["torque_gain"] = (0.0, 100.0)
    assert mt.simulated_limit(cfg, "smc", "gain_up") == math.inf
    assert mt.simulated_limit(cfg, "smc", "gain_down") == 0.0
    monkeypatch.setattr(mt, "is_unstable", lambda c, name: True)
    assert mt.simulated_limit(cfg, "smc", "delay") is None
