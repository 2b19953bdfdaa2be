"""The fit on the excitation played against the model offline (known truth, exact timing), the excitation's
signals and the step's position guard. The same over the bus against the emulator: test_identify_bench.py."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from flexrt.app.identify import fit_run
from flexrt.config import load_config
from flexrt.config.identify import IdentifyConfig
from flexrt.errors import ConfigError, IdentifyError
from flexrt.ident.excitation import excitation
from flexrt.ident.excitestep import controller_view, identification_config
from tests.support.excite import excite_offline
from tests.support.ident import errors


def with_identify(cfg, **kw):
    return dataclasses.replace(cfg, identify=dataclasses.replace(cfg.identify, **kw))


@pytest.mark.parametrize("kind", ["multisine", "prbs"])
def test_both_excitations_are_bounded_tapered_and_reproducible(kind: str) -> None:
    a = excitation(kind, 0.3, (0.5, 12.0), 10.0, 1000.0, 7)
    assert a.shape == (10000,) and np.max(np.abs(a)) <= 0.3 + 1e-12 and np.max(np.abs(a)) > 0.29
    assert a[0] == 0.0 and abs(a[-1]) < 1e-3  # no torque step at either end
    assert np.array_equal(a, excitation(kind, 0.3, (0.5, 12.0), 10.0, 1000.0, 7))
    assert not np.array_equal(a, excitation(kind, 0.3, (0.5, 12.0), 10.0, 1000.0, 8))
    power = np.abs(np.fft.rfft(a)) ** 2
    f = np.fft.rfftfreq(a.size, 1e-3)
    if kind == "multisine":  # its lines are in the band
        assert power[(f >= 0.45) & (f <= 12.05)].sum() > 0.99 * power.sum()
    else:  # a random binary of 1 / 24 Hz bits: its sinc spectrum's main lobe holds most of its power
        assert power[f <= 24.0].sum() > 0.8 * power.sum()


def test_offline_the_fit_finds_the_true_plant(root: Path, tmp_path: Path) -> None:
    cfg = with_identify(load_config(root / "config" / "default.yaml"), duration=12.0)
    excite_offline(cfg, tmp_path / "records.npz")
    summary = fit_run(controller_view(identification_config(cfg)), tmp_path / "records.npz", tmp_path)
    err = errors(summary, cfg)
    assert all(abs(err[k]) < 0.01 for k in ("I", "J", "K", "MgL")), err
    assert all(abs(err[k]) < 0.1 for k in ("a1", "a2")), err
    assert summary["identified"] and summary["warnings"] == [], summary["warnings"]
    assert summary["torque_delay_periods"] == 1  # the drive's timing: the command acts from the next SYNC
    for name in ("identify.json", "identified.yaml", "validation.png", "excitation.png"):
        assert (tmp_path / name).stat().st_size > 0
    pasted = load_config(root / "config" / "default.yaml")  # identified.yaml pastes over the plant: section
    import yaml

    plant = yaml.safe_load((tmp_path / "identified.yaml").read_text())["plant"]
    assert plant["I"] == pytest.approx(summary["parameters"]["I"]["value"], rel=1e-5)
    assert plant["M"] * plant["g"] * plant["L"] == pytest.approx(summary["parameters"]["MgL"]["value"], rel=1e-5)
    assert pasted.plant.g == plant["g"]


def test_the_guard_ramps_the_excitation_out_and_stops_before_the_limits(root: Path, tmp_path: Path) -> None:
    cfg = with_identify(load_config(root / "config" / "default.yaml"), duration=12.0, amplitude=0.6,
                        link_limits=(-0.25, 0.25))
    step = excite_offline(cfg, tmp_path / "records.npz")
    assert step.tripped_at is not None and step.diverged()
    with np.load(tmp_path / "records.npz") as r:
        y = r["y"]
    assert np.nanmax(np.abs(y)) < 0.25  # the link never left the limits
    stop = round(step.tripped_at * cfg.rate_hz)
    assert len(y) - stop == pytest.approx(300, abs=2)  # GUARD_HOLD after the trip, then the run stops
    # the fit replays the step on the records and knows where it stopped: too early here to fit anything
    with pytest.raises(IdentifyError, match=rf"position guard stopped it at t = {step.tripped_at:.2f} s"):
        fit_run(controller_view(identification_config(cfg)), tmp_path / "records.npz", tmp_path)


def test_a_guard_trip_after_enough_data_is_a_warning_with_its_time(root: Path, tmp_path: Path) -> None:
    cfg = with_identify(load_config(root / "config" / "default.yaml"), duration=12.0, amplitude=0.6)
    step = excite_offline(cfg, tmp_path / "records.npz")
    assert step.tripped_at is not None and step.tripped_at > cfg.identify.settle + 1.0
    summary = fit_run(controller_view(identification_config(cfg)), tmp_path / "records.npz", tmp_path)
    assert summary["guard_tripped_at_s"] == step.tripped_at
    assert summary["excitation"]["seconds_used"] == pytest.approx(step.tripped_at - cfg.identify.settle, abs=2e-3)
    assert any(f"position guard stopped the excitation at t = {step.tripped_at:.2f} s" in w
               for w in summary["warnings"])


def test_a_run_too_short_to_fit_is_an_identify_error(root: Path, tmp_path: Path) -> None:
    cfg = with_identify(load_config(root / "config" / "default.yaml"), duration=1.0)
    excite_offline(cfg, tmp_path / "records.npz")
    with pytest.raises(IdentifyError, match="too short: 1.00 s of excitation recorded"):
        fit_run(controller_view(identification_config(cfg)), tmp_path / "records.npz", tmp_path)


@pytest.mark.parametrize(("change", "message"), [
    ({"link_limits": (0.1, 0.5)}, "identify.link_limits: needs low + guard_margin < operating_point"),
    ({"band": (12.0, 1.0)}, "identify.band: needs low < high < rate_hz / 2"),
    ({"amplitude": 0.0}, "identify.amplitude: must be in (0, 1000] N m"),
])
def test_a_bad_identify_section_is_a_config_error(root: Path, change: dict, message: str) -> None:
    from flexrt.config import validate

    cfg = load_config(root / "config" / "default.yaml")
    with pytest.raises(ConfigError, match=re.escape(message)):
        validate(dataclasses.replace(cfg, identify=dataclasses.replace(IdentifyConfig(), **change)))


def test_a_run_stopped_before_control_is_an_empty_excitation_not_an_error(tmp_path: Path) -> None:
    """CI: a second excitation run stopped on missed samples before control began; its records hold only
    bring-up rows (k = -1). They load as no samples, and add nothing to the fit."""
    from flexrt.ident.data import load_run

    cfg = load_config(Path(__file__).resolve().parents[2] / "config" / "default.yaml")
    n = 30
    path = tmp_path / "records.npz"
    np.savez(path, k=np.full(n, -1), y=np.full(n, np.nan), q1=np.full(n, np.nan), u=np.zeros(n),
             wake_lateness_us=np.zeros(n))
    ex = load_run(path, cfg, 0, 1000)
    assert ex.data.y.size == 0 and ex.gap.size == 0 and ex.missing == 0
