"""`flexrt check` and the margins end to end: the table and the JSON report, a controller that requires margins
and misses them (exit 1, one line naming R1-R5), and bad margins / true-plant input (one line, exit 2)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

TIMEOUT = 120.0
MARGIN_KEYS = {"nominal", "true", "worst_corner", "least_damped_corner", "wide_corners_stable", "true_gain",
               "true_delay"}
PLANT_KEYS = {"radius", "stable", "least_damped", "gain", "gain_db", "delay_margin", "sensitivity"}


def _check(root: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "flexrt", "check", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=TIMEOUT, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})


def _variant(root: Path, tmp: Path, text: str) -> Path:
    """A config that extends config/default.yaml (copied beside it: extends names a file of the same folder)."""
    (tmp / "default.yaml").write_text((root / "config" / "default.yaml").read_text())
    p = tmp / "variant.yaml"
    p.write_text("extends: default.yaml\n" + text)
    return p


def _no_constant(name: str) -> None:
    raise AssertionError(f"JSON holds {name}")


def test_check_default_prints_the_margins_and_passes(root: Path) -> None:
    r = _check(root, root, "config/default.yaml")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    for name in ("design_a", "design_e", "smc"):
        assert name in r.stdout
    assert "R1-R5 (not required)" in r.stdout and "margins missed" not in r.stdout
    assert "+1.41 dB" in r.stdout and "4.97" in r.stdout  # design A on the P15 plant: x1.176, 4.97 periods


def test_check_json_is_strict_json_with_every_controllers_margins(root: Path) -> None:
    r = _check(root, root, "config/default.yaml", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout, parse_constant=_no_constant)  # no Infinity, -Infinity or NaN
    assert set(rep["controllers"]) == {"design_a", "design_e", "robust_link", "robust_dual", "smc"}
    for name, c in rep["controllers"].items():
        m = c["margins"]
        assert MARGIN_KEYS <= set(m), name
        for plant in ("nominal", "true", "worst_corner"):
            assert PLANT_KEYS <= set(m[plant]), (name, plant)
            assert m[plant]["stable"] is True
        assert [q["name"] for q in c["requirements"]] == ["R1", "R2", "R3", "R4", "R5"]
        robust = name.startswith("robust_")  # the shipped robust designs require R1-R5 and meet them
        assert c["require_margins"] is robust and c["meets_requirements"] is robust, name
        assert c["simulated"]["true_stable"] is True and c["simulated"]["corners_stable"] == [16, 16], name
    a, e, smc = (rep["controllers"][n]["margins"] for n in ("design_a", "design_e", "smc"))
    assert a["true"]["gain"][1] == pytest.approx(1.176, rel=3e-3)
    assert e["true"]["gain"][1] == pytest.approx(1.09, rel=3e-3)
    assert a["true"]["delay_margin"] == pytest.approx(4.97, rel=3e-3)
    assert e["true"]["delay_margin"] == pytest.approx(1.48, rel=3e-3)
    assert e["least_damped_corner"]["frequency_hz"] == pytest.approx(43.9, abs=0.1)
    assert e["least_damped_corner"]["damping"] == pytest.approx(0.005, abs=6e-4)
    assert smc["true"]["gain"][0] == 0.0 and smc["true"]["gain_db"][0] == "-inf"  # no lower margin: a string
    assert a["wide_corners_stable"] == [10, 16]


def test_a_controller_that_requires_margins_and_misses_them_fails_check(root: Path, tmp_path: Path) -> None:
    p = _variant(root, tmp_path, "controllers:\n  design_a: {require_margins: true}\n")
    r = _check(root, tmp_path, p.name)
    assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    verdict = r.stderr.strip().splitlines()  # the verdict is one line on stderr, as a user mistake's would be
    assert len(verdict) == 1 and "margins missed" not in r.stdout
    line = verdict[0]
    assert line.startswith("flexrt check: margins missed by controllers that require them: design_a: R1 (")
    for q in ("R1", "R2", "R3", "R4", "R5"):
        assert f"{q} (" in line
    assert "design_e" not in line and "smc" not in line  # they do not require margins
    assert "R3 (corner I- J- K+ MgL+, 57.9 Hz zeta 0.061)" in line
    assert "R1-R5 (required)" in r.stdout


def test_a_controller_that_requires_margins_it_meets_passes(root: Path, tmp_path: Path) -> None:
    """SMC misses only R1 and R4 by its linearisation; with those off its requirement holds."""
    p = _variant(root, tmp_path, "controllers:\n  smc: {require_margins: true}\n"
                                 "margins: {gain_nominal: null, gain_corners: null, wide_spread: null}\n")
    r = _check(root, tmp_path, p.name, "--json")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    smc = json.loads(r.stdout, parse_constant=_no_constant)["controllers"]["smc"]
    assert smc["require_margins"] is True and smc["meets_requirements"] is True
    assert [q["name"] for q in smc["requirements"]] == ["R2", "R3", "R5"]


@pytest.mark.parametrize(("text", "message"), [
    ("margins: {gain_nominal: [1.2, 2]}\n",
     "flexrt check: margins.gain_nominal: needs low <= 1 <= high (the design's own gain), got [1.2, 2]"),
    ("plant: {drive_train: {frequency_ratio: 3, frequency_hz: 100}}\n",
     "flexrt check: plant.drive_train: give exactly one of frequency_ratio and frequency_hz"),
    ("margins: {drive_train: {frequency_hz: 100, frequency_ratio: 2}}\n",
     "flexrt check: margins.drive_train: give exactly one of frequency_ratio and frequency_hz"),
    ("plant: {torque_gain: 0}\n", "flexrt check: plant.torque_gain: must be in (0, 100]"),
    ("margins: {delay_periods: 25}\n", "flexrt check: margins.delay_periods: must be in [0, 20] periods"),
])
def test_bad_margins_or_true_plant_input_is_one_line(root: Path, tmp_path: Path, text: str, message: str) -> None:
    p = _variant(root, tmp_path, text)
    r = _check(root, tmp_path, p.name)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert len(lines) == 1 and lines[0].startswith(message), lines
