"""The shipped robust designs (robust_link, robust_dual at each rate) meet what they were found under: R1-R5 of
``margins:`` at the nominal plant and every +/-15 % corner, the per-rate rule of ``benchmarks/rate_redesign.py
--margins`` (settling, every trial plant stable by the unstable verdict, torque TV within design A's at that rate),
and the issue's tracking bound at 1 kHz; and the rule script, given --margins, starts from a design that misses
them and says which."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks.rate_redesign import figures
from flexrt.config import load_config
from flexrt.sim.robustness import requirements
from flexrt.sim.trial import run_trial

DESIGNS = [("default", "robust_link", 1000), ("default", "robust_dual", 1000),
           ("two_encoder_500hz", "robust_link", 500), ("two_encoder_500hz", "robust_dual", 500),
           ("two_encoder_2khz", "robust_link", 2000), ("two_encoder_2khz", "robust_dual", 2000)]
WORST_CORNER_BOUND = {"robust_link": 4.5e-3, "robust_dual": 2.5e-3}  # [rad] the targets, at 1 kHz


@pytest.mark.parametrize(("config", "name", "rate"), DESIGNS)
def test_each_robust_design_meets_r1_to_r5_and_the_rule(root: Path, config: str, name: str, rate: int) -> None:
    cfg = load_config(root / "config" / f"{config}.yaml")
    assert cfg.rate_hz == rate and cfg.controllers[name].require_margins
    missed = [(r.name, r.where, r.value) for r in requirements(cfg, name) if not r.met]
    assert not missed
    f = figures(cfg, name, cfg.controllers[name], rate, settle=1.0, margins=True)
    assert "fail" not in f, f
    assert f["radius"] <= np.exp(-1.0 / rate)
    a = run_trial(cfg, "design_a", threads=1)
    assert f["tv"] <= a.tv[0] and f["tv"] <= 2.5  # N m/s on P15: within design A's at the rate, and the issue's


@pytest.mark.parametrize("name", ["robust_link", "robust_dual"])
def test_the_1khz_robust_designs_track_within_the_bound_at_every_corner(root: Path, name: str) -> None:
    cfg = load_config(root / "config" / "default.yaml")
    tr = run_trial(cfg, name, threads=1)
    assert tr.all_stable
    assert float(np.max(tr.rms_e1)) <= WORST_CORNER_BOUND[name]  # P15 and the 16 corners


def test_the_rule_script_with_margins_names_what_design_a_misses(root: Path) -> None:
    r = subprocess.run([sys.executable, "benchmarks/rate_redesign.py", "--rate", "1000", "--base", "design_a",
                        "--margins", "--trials", "1"], capture_output=True, text=True, cwd=root, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr  # design A, trial 0, is no robust design
    assert "none of 1 trials met the rule" in r.stdout
    assert "'fail': 'margins R1 R2 R3 R4 R5'" in r.stdout
