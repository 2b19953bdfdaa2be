"""Design E at 500 Hz, 1 kHz and 2 kHz: each shipped design meets the rule it was found by
(``benchmarks/rate_redesign.py``); the script runs end to end from design E."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks.rate_redesign import figures
from flexrt.config import load_config
from flexrt.sim.trial import run_trial


@pytest.mark.parametrize(("config", "rate"), [("two_encoder_500hz", 500), ("two_encoder", 1000),
                                              ("two_encoder_2khz", 2000)])
def test_each_rates_design_meets_the_rule(root: Path, config: str, rate: int) -> None:
    cfg = load_config(root / "config" / f"{config}.yaml")
    assert cfg.rate_hz == rate
    f = figures(cfg, "design_e", cfg.controllers["design_e"], rate, settle=1.0)
    assert "fail" not in f, f
    assert f["radius"] <= np.exp(-1.0 / rate)  # every corner's slowest mode settles within 1 s
    a = run_trial(cfg, "design_a", threads=1)
    assert f["tv"] <= a.tv[0]  # no more torque TV than design A at the same rate
    assert f["e1"][0] < a.rms_e1[0] * 1e3  # and better tracking on P15


def test_the_rule_script_at_1khz_finds_nothing_better_than_design_e_in_3_seeded_trials(root: Path) -> None:
    r = subprocess.run([sys.executable, "benchmarks/rate_redesign.py", "--rate", "1000", "--trials", "3"],
                       capture_output=True, text=True, cwd=root, timeout=600)
    assert r.returncode == 0, r.stderr
    best = next(line for line in r.stdout.splitlines() if line.startswith("best"))
    assert "k factors [1.852, 2.262, 3.19, 2.11], kappa 0.009115, radius 514.6 rad/s, torque_lowpass 120.7 rad/s, " \
        "wn 754.7 rad/s" in best, r.stdout  # design E of config/default.yaml: trial 0
    assert "yaml: k: [98.347, 95.925, 164.94, 142.851]" in r.stdout
