"""``flexrt identify`` on the bench: the excitation step in the controller process, the emulated drive in its own,
real CAN frames between them on the embedded loopback bus, and the fit on the controller's records alone.

Two true plants other than config/default.yaml's P15, inside +/-25 % (P15 itself, 24 s: the README's figures):
``soft`` (I +25 %, J -10 %, K -25 %, MgL +25 %) and ``heavy`` (I +20 %, J +20 %, K -20 %, MgL -25 %), 12 s of
excitation each at the real rate (hil.time_scale 1: the wall clock, as flexrt hil runs; a stiffer joint, I/K half
of P15's, needs more than 12 s on this shared VM: the README), and a weak excitation
(3 mN m) that must come out as low confidence, never a confident wrong answer. A run a host stall stops early is
run again (at most twice): a stall costs data, not correctness, and this VM is shared.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexrt.app.identify import data_lost, fit_run, identify
from flexrt.config import load_config, to_mapping
from flexrt.errors import IdentifyError
from flexrt.ident.excitestep import controller_view, identification_config
from flexrt.master.records import FLAG_MISSED
from tests.support.ident import errors

pytestmark = pytest.mark.realtime  # the real-time tier: real processes on the wall clock

PLANTS = {"soft": {"I": 0.25, "J": -0.10, "K": -0.25, "MgL": 0.25},
          "heavy": {"I": 0.20, "J": 0.20, "K": -0.20, "MgL": -0.25}}
TOLERANCE = {"I": 0.03, "J": 0.03, "K": 0.03, "MgL": 0.03, "a1": 0.25, "a2": 0.25}
ATTEMPTS = 3


def _config(root: Path, tmp: Path, perturbation: dict[str, float], **identify_kw: float) -> tuple:
    cfg = load_config(root / "config" / "default.yaml")
    cfg = dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, perturbation=perturbation),
                              identify=dataclasses.replace(cfg.identify, **identify_kw))
    path = tmp / "config.yaml"
    path.write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    return cfg, path


def _identify(cfg, path: Path, out: Path) -> dict:
    """identify(), again after a run a host stall cut short (the reason is in run_error) or thinned by missing more
    than :data:`MISSED_SHARE` of its samples (the run's own count); the first clean summary, else the least thinned.
    CI saw one stopped after 4 s or more whose fit was honest (I, K, MgL 12-13 % off with 12 % std, so not
    "identified") but short of the tolerance this test holds a full run to, and one whose three runs all missed
    more than 1 % (the drive's second TPDO after the deadline on a slow host)."""
    summaries: list[dict] = []
    for attempt in range(ATTEMPTS):
        try:
            res = identify(cfg, path, out / f"attempt{attempt}", log=lambda s: None)
        except IdentifyError as e:
            if attempt + 1 < ATTEMPTS and data_lost(str(e), "emulator"):  # identify's own re-runs did not suffice
                continue
            if summaries:
                break
            raise
        summaries.append(res.summary)
        if res.run_error is not None and data_lost(res.run_error, "emulator"):
            continue
        if _missed_share(res.summary) <= MISSED_SHARE:
            return res.summary
    return min(summaries, key=_missed_share)


MISSED_SHARE = 0.01  # a run that missed more of its samples than this was thinned by the host, not by identify


def _missed_share(summary: dict) -> float:
    """The share of the excitation's samples the run itself reports missed (a busy host's gaps: CI saw 1.7 % in a
    completed run, its fit 3.6-4 % off where clean runs are within 3 %)."""
    ex = summary["excitation"]
    return summary["missed_samples"] / max(1.0, ex["seconds_used"] * ex["rate_hz"])


def _longest(tmp: Path, name: str) -> Path:
    """The ``name`` of the run folder (any attempt, any run of it) with the most records: a stalled run is short."""
    return max(tmp.glob(f"attempt*/bench*/{name}"), key=lambda p: (p.parent / "records.npz").stat().st_size)


@pytest.fixture(scope="module")
def soft(root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    tmp = tmp_path_factory.mktemp("soft")
    cfg, path = _config(root, tmp, PLANTS["soft"], duration=12.0)
    return cfg, _identify(cfg, path, tmp), tmp


def _check_recovered(cfg, summary: dict) -> None:
    """Within :data:`TOLERANCE` on a run the host left whole. On one it thinned in every attempt (the run's own
    count of missed samples over :data:`MISSED_SHARE`), the fit must still be honest: each error within the
    tolerance or three of its own standard deviations; then the accuracy claim
    is skipped with the count, since the data it needs did not reach the controller."""
    err = errors(summary, cfg)
    assert summary["excitation"]["seconds_planned"] <= 30.0 and summary["excitation"]["rate_hz"] == 1000.0
    lo, hi = summary["link_limits_rad"]
    assert lo < summary["link_range_rad"][0] and summary["link_range_rad"][1] < hi  # the link stayed inside
    for name, p in summary["parameters"].items():  # identified means within the tolerance by two std or more
        if p["confidence"] == "identified":
            assert 2.0 * p["relative_std"] <= TOLERANCE[name]
    thinned = _missed_share(summary)
    if thinned > MISSED_SHARE:
        params = summary["parameters"]
        assert all(abs(err[k]) <= max(TOLERANCE[k], 3.0 * params[k]["relative_std"]) for k in err), \
            (err, summary["warnings"])
        pytest.skip(f"every run lost samples to the host: the least thinned missed {100 * thinned:.1f} % "
                    f"(bound {100 * MISSED_SHARE:g} %); its fit is within its own 3-std bars: {err}")
    assert all(abs(err[k]) <= TOLERANCE[k] for k in err), (err, summary["warnings"])


def test_soft_plant_is_recovered_over_the_bus(soft: tuple) -> None:
    cfg, summary, _ = soft
    _check_recovered(cfg, summary)


def test_heavy_plant_is_recovered_over_the_bus(root: Path, tmp_path: Path) -> None:
    cfg, path = _config(root, tmp_path, PLANTS["heavy"], duration=12.0)
    _check_recovered(cfg, _identify(cfg, path, tmp_path))


def test_the_fit_never_reads_the_perturbation(soft: tuple) -> None:
    """The same records fitted with the config as the controller sees it, and with the true plant's perturbation
    (the emulator's secret) replaced by another: the same numbers, bit for bit."""
    cfg, summary, tmp = soft
    records = _longest(tmp, "records.npz")
    run_cfg = identification_config(cfg)
    a = fit_run(controller_view(run_cfg), records, tmp / "a")
    other = dataclasses.replace(run_cfg, plant=dataclasses.replace(run_cfg.plant, perturbation={"I": -0.5, "K": 2.0}))
    b = fit_run(other, records, tmp / "b")
    c = fit_run(run_cfg, records, tmp / "c")
    for name in a["parameters"]:
        assert a["parameters"][name]["value"] == b["parameters"][name]["value"] == c["parameters"][name]["value"]


def test_both_encoders_are_recorded_over_the_compact_dual_layout(soft: tuple) -> None:
    _, _, tmp = soft
    bench = _longest(tmp, "config.yaml").parent
    used = yaml.safe_load((bench / "config.yaml").read_text())
    assert used["drive"]["pdo_layout"] == "compact_dual"
    with np.load(bench / "records.npz") as r:
        ctl = r["k"] >= 0
        y, qm, flags = r["y"][ctl], r["q1"][ctl], r["flags"][ctl]
        ok = np.isfinite(y)
        assert ok.sum() > 1000 and np.array_equal(ok, np.isfinite(qm))  # 0x6064 in every sample with the link
        assert ((flags[~ok] & FLAG_MISSED) != 0).all()  # and every sample without them counted as missed
        assert np.nanmax(np.abs(y - qm)) < 0.05 and np.nanstd(y - qm) > 1e-4  # a joint that deflects


def test_weak_excitation_is_low_confidence_not_a_confident_wrong_answer(root: Path, tmp_path: Path) -> None:
    cfg, path = _config(root, tmp_path, {"I": 0.15, "J": -0.15, "K": -0.15, "MgL": 0.15}, duration=5.0,
                        amplitude=0.003)
    for attempt in range(ATTEMPTS):  # a run the host starved of samples has nothing to fit: exit 7, it says why
        out = tmp_path / f"out{attempt}"
        r = subprocess.run([sys.executable, "-m", "flexrt", "identify", str(path), "--out", str(out)],
                           capture_output=True, text=True, timeout=240)
        if (out / "identify.json").exists():
            break
        said = r.stdout + r.stderr
        assert r.returncode == IdentifyError.exit_code and data_lost(said, "emulator"), said
    else:
        pytest.skip(f"every identification lost its data to the host: {r.stderr.strip()[-300:]}")
    summary = json.loads((out / "identify.json").read_text())
    if summary["run_error"] is None:  # (a stall that stopped it early: the same verdict is asked of what ran)
        assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    assert not summary["identified"] and "low confidence:" in r.stdout
    assert any(w.startswith("weak excitation") for w in summary["warnings"])
    err = errors(summary, cfg)
    for name, p in summary["parameters"].items():
        assert p["confidence"] == "low" or abs(err[name]) <= TOLERANCE[name], (name, p, err[name])
