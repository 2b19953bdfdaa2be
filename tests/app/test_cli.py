"""`flexrt sim` and `flexrt check` end to end: run folder contents, metrics.json schema, JSON report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

KEYS = {"kind", "diverged", "diverged_at", "rms_e1", "max_e1", "rms_tau", "tv_tau", "rms_err_x2", "rms_err_x3",
        "rms_err_x4", "rms_err_lumped_d"}


def _run(root: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flexrt", *args], cwd=root, capture_output=True, text=True,
                          timeout=300, env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"})


def _short_config(root: Path, tmp: Path, name: str, **patch) -> Path:
    data = yaml.safe_load((root / "config" / name).read_text())
    data.update(patch)
    p = tmp / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_sim_writes_the_run_folder(root: Path, tmp_path: Path) -> None:
    cfg = _short_config(root, tmp_path, "default.yaml", duration=3.0, metrics={"window": [1.0, 3.0]})
    out = tmp_path / "run"
    r = _run(root, "sim", str(cfg), "--out", str(out), "--monte-carlo", "6", "--seed", "3")
    assert r.returncode == 0, r.stderr
    assert "design_a" in r.stdout and "smc" in r.stdout and "RMS e1" in r.stdout
    for f in ("config.yaml", "trace.npz", "trace.csv", "metrics.json", "fig3_tracking.png", "fig4_control.png",
              "fig5_states.png", "fig6_disturbance.png", "monte_carlo.png"):
        assert (out / f).stat().st_size > 0, f
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["controllers"]) == {"design_a", "design_e", "robust_link", "robust_dual", "smc"}
    for entry in m["controllers"].values():
        assert KEYS <= set(entry)
        assert entry["diverged"] is False and entry["diverged_at"] is None
        assert entry["unstable"] is False and entry["unstable_reason"] is None
    assert m["controllers"]["design_a"]["rms_e1"] < m["controllers"]["smc"]["rms_e1"]
    mc = m["monte_carlo"]["controllers"]["design_a"]
    assert mc["fraction_stable"] == 1.0 and set(mc["rms_e1"]) == {"p5", "p50", "p95", "max"}
    assert mc["diverged"] == 0 and mc["unstable"] == 0
    assert "(diverged 0, unstable 0)" in r.stdout
    tr = np.load(out / "trace.npz")
    assert tr["design_a/t"].shape == (3000,)
    csv_head = (out / "trace.csv").read_text().splitlines()[0].split(",")
    assert "design_a.q1" in csv_head and "smc.u" in csv_head
    assert yaml.safe_load((out / "config.yaml").read_text())["rate_hz"] == 1000.0


def test_sim_paper_reports_divergence_not_a_crash(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "paper"
    r = _run(root, "sim", str(root / "config" / "paper.yaml"), "--out", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "diverged" in r.stdout
    m = json.loads((out / "metrics.json").read_text())["controllers"]["paper_cfb"]
    assert m["diverged"] is True and 0.0 < m["diverged_at"] < 0.01 and m["rms_e1"] is None


def test_check_json(root: Path) -> None:
    r = _run(root, "check", str(root / "config" / "paper.yaml"), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)["controllers"]["paper_cfb"]
    assert rep["observer_radius"] > 1.0 and rep["stable"] is False
    assert set(rep["closed_loop_radius"]) == {"nominal", "worst_corner"}
    r = _run(root, "check", str(root / "config" / "default.yaml"))
    assert r.returncode == 0 and "design_a" in r.stdout and "UNSTABLE" not in r.stdout
