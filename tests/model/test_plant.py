"""Plant model: energy conservation, equilibrium, friction shape, references."""

from __future__ import annotations

import math

import pytest

from flexrt.model.plant import Plant, PlantParams, energy, friction
from flexrt.model.trajectories import SineReference, SmoothStepReference


def test_energy_conserved_without_friction_input_or_gravity() -> None:
    p = PlantParams(a1=0.0, a2=0.0, g=0.0)
    plant = Plant(p, substep=1e-5)
    x = (0.05, 0.0, -0.05, 0.0)  # spring preloaded
    e0 = energy(x, p)
    t = 0.0
    for _ in range(200):  # 0.2 s, ~8 periods of the joint mode
        x = plant.advance(x, t, 0.0, 1e-3)
        t += 1e-3
    assert e0 > 1e-3
    assert abs(energy(x, p) - e0) / e0 < 1e-8


def test_energy_with_gravity_conserved_too() -> None:
    p = PlantParams(a1=0.0, a2=0.0)
    plant = Plant(p, substep=1e-5)
    x = (0.3, 0.0, 0.3, 0.0)
    e0 = energy(x, p)
    for k in range(100):
        x = plant.advance(x, k * 1e-3, 0.0, 1e-3)
    assert abs(energy(x, p) - e0) / e0 < 1e-7


def test_hanging_equilibrium_stays_put() -> None:
    plant = Plant(PlantParams(), substep=1e-4)
    x = (0.0, 0.0, 0.0, 0.0)
    for k in range(100):
        x = plant.advance(x, k * 1e-3, 0.0, 1e-3)
    assert max(abs(v) for v in x) == 0.0


def test_static_torque_balance() -> None:
    # with motor torque tau held and everything at rest, the equilibrium has K (q2 - q1) = MgL sin q1 = tau
    p = PlantParams()
    q1 = 0.2
    tau = p.mgl * math.sin(q1)
    q2 = q1 + tau / p.K
    plant = Plant(p, substep=1e-4)
    d = plant.derivative((q1, 0.0, q2, 0.0), 0.0, tau)
    assert d == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-9)


def test_friction_is_resistive_with_stribeck_hump() -> None:
    p = PlantParams()
    vs = [0.01 * i for i in range(1, 300)]
    f = [friction(v, p) for v in vs]
    assert all(fi < 0 for fi in f)
    assert friction(-0.5, p) == pytest.approx(-friction(0.5, p))
    peak = max(-fi for fi in f)
    v_peak = vs[f.index(-peak)]
    assert peak == pytest.approx(0.0221, rel=0.02)  # breakaway of control-design.md
    assert v_peak == pytest.approx(0.16, abs=0.03)
    assert -friction(3.0, p) < peak  # falls off past the hump


def test_perturbation_scales_mgl_not_friction() -> None:
    p = PlantParams().perturbed(0.15, -0.15, -0.15, 0.15)
    assert p.I == pytest.approx(1.35e-4 * 1.15)
    assert p.J == pytest.approx(2.16e-3 * 0.85)
    assert p.K == pytest.approx(7.47 * 0.85)
    assert p.mgl == pytest.approx(0.2 * 9.8 * 0.02 * 1.15)
    assert p.a1 == PlantParams().a1


@pytest.mark.parametrize("ref", [SineReference(2 * math.pi, 1.3, 0.1), SmoothStepReference(0.2, 1.2, 0.5, 0.8)])
def test_reference_derivatives_match_finite_differences(ref) -> None:
    h = 1e-5
    for t in (0.6, 0.9, 1.1):
        r = ref(t)
        rp, rm = ref(t + h), ref(t - h)
        for order in range(4):
            fd = (rp[order] - rm[order]) / (2 * h)
            assert fd == pytest.approx(r[order + 1], rel=1e-4, abs=1e-6)


def test_smooth_step_limits() -> None:
    ref = SmoothStepReference(0.2, 1.2, 0.5, 0.8)
    assert ref(0.0) == (0.2, 0.0, 0.0, 0.0, 0.0)
    assert ref(2.0) == (1.2, 0.0, 0.0, 0.0, 0.0)
    assert ref(0.9)[0] == pytest.approx(0.7)


def test_friction_is_the_same_on_both_backends() -> None:
    import numpy as np

    from flexrt.ops import ARRAY

    p = PlantParams()
    v = np.linspace(-3.0, 3.0, 601)
    # to rounding: numpy's vectorised tanh differs from math.tanh in the last bit for some arguments
    np.testing.assert_allclose(friction(v, p, ARRAY), [friction(float(x), p) for x in v], rtol=1e-14, atol=1e-18)


def test_friction_law_is_written_once() -> None:
    """Plant, observer, laws and the true-disturbance trace all call plant.friction: no other tanh anywhere."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "flexrt"
    calls = []
    for path in sorted([*root.glob("model/*.py"), *root.glob("control/*.py"), *root.glob("sim/*.py")]):
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef):
                for node in ast.walk(fn):
                    if isinstance(node, ast.Attribute) and node.attr == "tanh":
                        calls.append(f"{path.parent.name}/{path.name}:{fn.name}")
    assert sorted(set(calls)) == ["model/plant.py:friction"]
