"""The two-encoder observer (``observer.measure: [link, motor]``): its design, convergence, config and the law's
link-only path left as it was."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from flexrt.config import RunConfig, load_config
from flexrt.config.loader import from_mapping
from flexrt.control.ilodesign import IloGains, butterworth_poles, design_ilo2, error_system
from flexrt.control.observer import Ilo
from flexrt.control.runtime import ControlStep, observer_gains
from flexrt.errors import ConfigError
from flexrt.model.plant import Plant, PlantParams

P = PlantParams()
C = P.coefficients()


@pytest.mark.parametrize("T", [2e-3, 1e-3, 5e-4])
@pytest.mark.parametrize("radius", [400.0, 900.0])
def test_two_encoder_design_places_the_six_poles(T: float, radius: float) -> None:
    s = butterworth_poles(radius, 6)
    g = design_ilo2(C, T, s)
    assert g.outputs == 2 and g.L.shape == (4, 2) and g.mu2.shape == (4, 2)
    np.testing.assert_array_equal(np.diag(g.mu1), [0.0, 1.0, 0.0, 1.0])  # link-side and matched channels
    assert np.all(g.mu2[[0, 2], :] == 0.0)
    eig = np.linalg.eigvals(error_system(C, T, g))
    got = eig[np.abs(eig) > 1e-9]  # the two unused learning channels add eigenvalues at 0
    assert len(got) == 6
    for z in np.exp(s * T):  # each wanted pole is there (matched by distance: sorting splits near-equal reals)
        assert np.min(np.abs(got - z)) < 1e-6


def test_two_encoder_design_rejects_unpaired_or_wrong_count_poles() -> None:
    with pytest.raises(ValueError, match="6 poles"):
        design_ilo2(C, 1e-3, butterworth_poles(400.0, 5))
    with pytest.raises(ValueError, match="conjugate"):
        design_ilo2(C, 1e-3, np.array([-300 + 50j, -310 + 50j, -400, -500, -600, -700], dtype=complex))


def test_two_encoder_observer_separates_d1_and_d2() -> None:
    """Nominal plant, a constant torque on the motor and a constant one on the link: with both angles the observer
    recovers the states and d1, d2 apart (one encoder sees their lumped sum only)."""
    T = 1e-3
    d_motor, d_link = 0.02, 0.003  # [N m]
    plant = Plant(P, T / 10, disturbance=lambda t: d_motor)
    obs = Ilo(P, T, design_ilo2(C, T, butterworth_poles(500.0, 6)), friction_in_model=True)
    x: tuple[Any, ...] = (0.0, 0.0, 0.0, 0.0)
    for k in range(2000):
        u = 0.05 * np.sin(5 * k * T)
        obs.y_motor = x[2]
        obs.update(x[0], u)
        x = plant.advance(x, k * T, u, T)
        x = (x[0], x[1] + T * d_link / P.I, x[2], x[3])  # a link-side torque, impulse-integrated per period
    np.testing.assert_allclose(obs.xh, x, atol=2e-5, rtol=2e-3)
    assert obs.d2_hat == pytest.approx(d_motor / P.J, rel=2e-2)
    assert obs.d1_hat == pytest.approx(d_link / P.I, rel=2e-2)


def _two(cfg: RunConfig, name: str = "design_a") -> RunConfig:
    cc = cfg.controllers[name]
    o = dataclasses.replace(cc.observer, measure=("link", "motor"))
    return dataclasses.replace(cfg, controllers={**cfg.controllers, name: dataclasses.replace(cc, observer=o)})


def test_link_only_is_the_default_and_ignores_a_motor_angle(root) -> None:
    cfg = load_config(root / "config" / "default.yaml")
    assert cfg.controllers["design_a"].observer.measure == ("link",)
    a, b = ControlStep(cfg, "design_a", True), ControlStep(cfg, "design_a", True)
    assert not a.uses_motor
    for k in range(50):
        y = 1e-3 * k
        assert a(k, y) == b(k, y, motor=123.0)  # a link-only step never reads the motor angle
    assert a.observer.xh == b.observer.xh


def test_two_encoder_step_uses_the_motor_angle(root) -> None:
    cfg = _two(load_config(root / "config" / "default.yaml"))
    a, b = ControlStep(cfg, "design_a", True), ControlStep(cfg, "design_a", True)
    assert a.uses_motor
    a(0, 0.0, motor=0.0)
    b(0, 0.0, motor=1e-3)
    assert a.observer.xh != b.observer.xh
    c = ControlStep(cfg, "design_a", True)
    c(0, 0.0)  # no motor angle: its prediction, no innovation from it
    assert c.observer.xh == a.observer.xh


def _data(root, observer: dict[str, Any], layout: str = "compact_dual") -> dict[str, Any]:
    import yaml

    data = yaml.safe_load((root / "config" / "default.yaml").read_text())
    data["controllers"]["design_a"]["observer"] = {"friction_in_model": True, "delay_aware": True, **observer}
    data["drive"]["pdo_layout"] = layout
    data["hil"]["controller"] = "design_a"  # the bench's: its layout is checked against the motor encoder
    return data


@pytest.mark.parametrize("observer, message", [
    ({"measure": ["motor"], "design": {"radius": 500.0}}, "observer.measure: must be [link] or [link, motor]"),
    ({"measure": ["link", "speed"], "design": {"radius": 500.0}}, "measure"),
    ({"measure": ["link", "motor"], "design": {"pattern": "coincident", "radius": 500.0}}, "coincident poles"),
    ({"measure": ["link", "motor"], "design": {"pattern": "explicit", "poles": [-1, -2, -3, -4, -5]}}, "needs 6"),
    ({"measure": ["link", "motor"], "gains": {"L": [1, 2, 3, 4], "mu1": [0, 1, 0, 1], "mu2": [0, 1, 0, 1]}},
     "gains.L: needs 8 values"),
])
def test_bad_two_encoder_observer_config_is_one_line(root, observer: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")) as e:
        from_mapping(_data(root, observer), base=root / "config")
    assert "\n" not in str(e.value)


def test_the_bench_controller_needs_a_layout_with_the_motor_encoder(root) -> None:
    observer = {"measure": ["link", "motor"], "design": {"radius": 500.0}}
    for layout in ("compact_dual", "standard"):
        from_mapping(_data(root, observer, layout), base=root / "config")
    for layout in ("compact", "compact_stamped"):
        with pytest.raises(ConfigError, match=f"drive.pdo_layout: {layout} does not sample the motor encoder"):
            from_mapping(_data(root, observer, layout), base=root / "config")


def test_raw_two_encoder_gains_equal_the_design(root) -> None:
    T = 1e-3
    g = design_ilo2(C, T, butterworth_poles(600.0, 6))
    data = _data(root, {"measure": ["link", "motor"],
                        "gains": {"L": g.L.ravel().tolist(), "mu1": np.diag(g.mu1).tolist(),
                                  "mu2": g.mu2.ravel().tolist()}})
    cfg = from_mapping(data, base=root / "config")
    raw = observer_gains(cfg.controllers["design_a"], cfg_params(cfg), T)
    assert isinstance(raw, IloGains) and raw.outputs == 2
    np.testing.assert_array_equal(raw.L, g.L)
    np.testing.assert_array_equal(raw.mu2, g.mu2)


def cfg_params(cfg: RunConfig) -> PlantParams:
    from flexrt.model.build import nominal_params

    return nominal_params(cfg)


def test_a_time_stamped_two_encoder_sample_is_referred_back_to_the_grid() -> None:
    """Both angles of a sample taken ``offset`` after the grid, showing exactly the estimate moved there, are no
    innovation: the update equals the on-grid one; offset 0 is the update without it, bit for bit."""
    T = 1e-3
    g = design_ilo2(C, T, butterworth_poles(500.0, 6))
    x0 = (0.3, 6.0, 0.31, 5.5)
    a, b, c = (Ilo(P, T, g, True) for _ in range(3))
    for o in (a, b, c):
        o.reset(x0)
    a.y_motor = 0.31
    a.update(0.3, 0.05)
    b.y_motor = 0.31 + 80e-6 * 5.5
    b.update(0.3 + 80e-6 * 6.0, 0.05, 80e-6)
    assert a.xh == pytest.approx(b.xh, abs=1e-12) and a.gamma == pytest.approx(b.gamma, abs=1e-12)
    c.y_motor = 0.31
    c.update(0.3, 0.05, 0.0)
    assert c.xh == a.xh and c.gamma == a.gamma
