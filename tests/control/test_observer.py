"""ZOH discretisation, ILO design and convergence."""

from __future__ import annotations

import numpy as np
import pytest

from flexrt.control.ilodesign import (
    IloGains,
    butterworth_poles,
    design_ilo,
    design_poles,
    error_system,
    linear_part,
    spectral_radius,
)
from flexrt.control.linear import compile_affine, zoh
from flexrt.control.observer import Ilo
from flexrt.model.plant import Plant, PlantParams

P = PlantParams()
C = P.coefficients()


def test_zoh_matches_fine_integration() -> None:
    A = linear_part(C)
    B = np.array([[0.0], [0.0], [0.0], [C.b41]])
    T = 1e-3
    Phi, Gam = zoh(A, B, T)
    x0 = np.array([0.01, -0.2, 0.03, 0.5])
    u = 0.07
    # RK4 on x' = A x + B u with 10000 substeps
    x = x0.copy()
    h = T / 10000
    for _ in range(10000):
        k1 = A @ x + B[:, 0] * u
        k2 = A @ (x + 0.5 * h * k1) + B[:, 0] * u
        k3 = A @ (x + 0.5 * h * k2) + B[:, 0] * u
        k4 = A @ (x + h * k3) + B[:, 0] * u
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(Phi @ x0 + Gam[:, 0] * u, x, rtol=1e-9, atol=1e-12)


def test_compiled_affine_equals_matrix_product() -> None:
    rng = np.random.default_rng(3)
    M, N = rng.normal(size=(5, 5)), rng.normal(size=(5, 2))
    M[1, 2] = 0.0
    f = compile_affine(M, N)
    x, u = rng.normal(size=5), rng.normal(size=2)
    np.testing.assert_allclose(f(*x, *u), M @ x + N @ u, rtol=1e-12)
    xs = rng.normal(size=(5, 7))
    out = f(*xs, *np.ones((2, 7)))
    np.testing.assert_allclose(np.array(out), M @ xs + N @ np.ones((2, 7)), rtol=1e-12)


def test_design_reproduces_reference_gains_at_1khz() -> None:
    g = design_ilo(C, 1e-3, design_poles("coincident", 1300.0))
    assert g.mu2[3] == pytest.approx(3.70009e6, rel=1e-5)
    np.testing.assert_allclose(g.L, [1954.68, 2.50963e6, 37814.0, 1.60242e7], rtol=1e-5)
    g = design_ilo(C, 1e-3, butterworth_poles(400.0))
    assert g.mu2[3] == pytest.approx(97355.5, rel=1e-6)
    np.testing.assert_allclose(g.L, [949.799, 495403.3, 3611.30, 767172.4], rtol=1e-6)


@pytest.mark.parametrize("T", [2e-3, 1e-3, 5e-4])
@pytest.mark.parametrize("pattern", ["butterworth", "explicit"])
def test_design_places_poles_where_asked(T: float, pattern: str) -> None:
    s = (butterworth_poles(350.0) if pattern == "butterworth"
         else np.array([-300.0, -200 + 100j, -200 - 100j, -500.0, -450.0]))
    g = design_ilo(C, T, s)
    F = error_system(C, T, g)
    eig = np.linalg.eigvals(F)
    want = np.exp(s * T)
    # the 3 unused learning channels (mu1 = 0) add eigenvalues at 0
    got = sorted(eig[np.abs(eig) > 1e-9], key=lambda z: (z.real, z.imag))
    assert len(got) == 5
    np.testing.assert_allclose(np.sort_complex(np.array(got)), np.sort_complex(want), atol=1e-6)


def test_paper_gains_are_unstable() -> None:
    A = linear_part(C)
    L = np.array([0.81, 983.0, 12.36, 1079.0])
    eig = np.linalg.eigvals(A - np.outer(L, [1, 0, 0, 0]))
    assert eig.real.max() == pytest.approx(5.53, abs=0.01)
    g = IloGains.of(L, [0.45, 0.42, 0.38, 0.39], [0.12, 41.0, 0.39, 293.0])
    assert spectral_radius(C, 1e-3, g) > 1.0


def test_observer_converges_on_model_data() -> None:
    """Nominal plant with a constant matched disturbance: states and lumped disturbance are recovered."""
    T = 1e-3
    d = 0.02  # N m on the motor
    plant = Plant(P, T / 10, disturbance=lambda t: d)
    obs = Ilo(P, T, design_ilo(C, T, butterworth_poles(400.0)), friction_in_model=True)
    x = (0.0, 0.0, 0.0, 0.0)
    for k in range(1500):
        u = 0.05 * np.sin(5 * k * T)
        obs.update(x[0], u)
        x = plant.advance(x, k * T, u, T)
    np.testing.assert_allclose(obs.xh, x, atol=1e-5, rtol=1e-3)
    assert obs.lumped_hat() == pytest.approx(d / P.J, rel=5e-3)  # nonlinear terms held over T: 0.1 % bias


def test_a_time_stamped_sample_is_referred_back_to_the_grid() -> None:
    """A sample taken ``offset`` after the grid instant that shows exactly the estimate moved there (xh1 + offset
    xh2) is no innovation: the update equals the on-grid update of the estimate's own xh1; offset 0 is the
    update without it."""
    p = PlantParams()
    T = 1e-3
    g = design_ilo(p.coefficients(), T, design_poles("butterworth", 400.0))
    x0 = (0.3, 6.0, 0.31, 5.5)
    a, b, c = (Ilo(p, T, g, True) for _ in range(3))
    for o in (a, b, c):
        o.reset(x0)
    a.update(0.3, 0.05)
    b.update(0.3 + 80e-6 * 6.0, 0.05, 80e-6)
    assert a.xh == pytest.approx(b.xh, abs=1e-12) and a.gamma == pytest.approx(b.gamma, abs=1e-12)
    c.update(0.3, 0.05, 0.0)
    assert c.xh == a.xh and c.gamma == a.gamma
