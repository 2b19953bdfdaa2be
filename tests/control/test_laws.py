"""Each control law at a known state, the chain backstepping gains, filters by exact ZOH."""

from __future__ import annotations

import numpy as np
import pytest

from flexrt.control.command_filter import CommandFilters, filter_system
from flexrt.control.laws import CommandFilteredBackstepping, SlidingModeBackstepping, _chain_backstepping
from flexrt.model.plant import PlantParams, friction

P = PlantParams()
C = P.coefficients()
K = (53.1, 42.4, 51.7, 67.7)


def test_cfb_delta_at_rest_on_reference_needs_gravity_and_friction_only() -> None:
    law = CommandFilteredBackstepping(P, 1e-3, K, 800.0, 0.9, delta=True, coupling=0.01, initialise=True)
    q1 = 0.3
    q2 = q1 + P.mgl * np.sin(q1) / P.K  # static deflection holding the link
    r = (q1, 0.0, 0.0, 0.0, 0.0)
    tau = law(r, q1, (q1, 0.0, q2, 0.0), 0.0, 0.0)
    # at the static balance the law asks for the holding torque K (q2 - q1) = MgL sin q1
    assert tau == pytest.approx(P.mgl * np.sin(q1), rel=1e-9)


def test_cfb_delta_feeds_disturbance_estimates_through() -> None:
    law = CommandFilteredBackstepping(P, 1e-3, K, 800.0, 0.9, delta=True, coupling=0.01, initialise=True)
    base = law((0.0,) * 5, 0.0, (0.0,) * 4, 0.0, 0.0)
    law.reset()
    d2 = 50.0
    with_d = law((0.0,) * 5, 0.0, (0.0,) * 4, 0.0, d2)
    assert with_d - base == pytest.approx(-d2 / C.b41)


def test_cfb_paper_differs_from_delta_by_the_a23_coupling() -> None:
    xh = (0.01, 0.2, 0.015, 0.1)
    r = (0.0, 0.5, 0.0, -0.5, 0.0)
    paper = CommandFilteredBackstepping(P, 1e-3, K, 600.0, 0.9, delta=False, coupling=C.a23, initialise=True)
    # by hand, eq. 20-29 with initialised filters (b_i,1c = b_i, b_i,2c = 0, xi = 0)
    k1, k2, k3, k4 = K
    e1 = xh[0] - r[0]
    b1 = -k1 * e1 + r[1]
    e2 = xh[1] - b1
    b2 = (-k2 * e2 - C.a21 * xh[0] - C.a22 * np.sin(xh[0]) - e1) / C.a23
    e3 = xh[2] - b2
    b3 = -k3 * e3 - C.a23 * e2
    e4 = xh[3] - b3
    want = (-k4 * e4 - C.a41 * xh[0] - C.a42 * xh[2] - e3) / C.b41 - friction(xh[3], P)
    assert paper(r, xh[0], xh, 0.0, 0.0) == pytest.approx(want, rel=1e-12)


def test_chain_backstepping_closed_loop_poles_are_stable() -> None:
    g = _chain_backstepping(K)
    roots = np.roots([1.0, g[3], g[2], g[1], g[0]])
    assert np.all(roots.real < 0)
    # backstepping's cross terms move the poles only a little from -c_i
    assert sorted(-roots.real) == pytest.approx(sorted(K), rel=0.02)


def test_smc_equivalent_control_and_switching() -> None:
    smc = SlidingModeBackstepping(P, K, eta=0.17, boundary_layer=None)
    x = (0.0, 0.0, 0.0, 0.0)
    u0 = smc((0.0,) * 5, 0.0, x, 0.0, 0.0)
    assert u0 == 0.0  # on the manifold at rest: no switching (sign(0) = 0), nothing to cancel
    u1 = smc((-1e-3, 0.0, 0.0, 0.0, 0.0), 0.0, x, 0.0, 0.0)  # behind the reference
    smc.switching = False
    u_eq = smc((-1e-3, 0.0, 0.0, 0.0, 0.0), 0.0, x, 0.0, 0.0)
    assert u1 - u_eq == pytest.approx(-0.17 * np.sign(smc.s))
    bl = SlidingModeBackstepping(P, K, eta=0.17, boundary_layer=1e9)
    u_bl = bl((-1e-3, 0.0, 0.0, 0.0, 0.0), 0.0, x, 0.0, 0.0)
    assert abs(u_bl - u_eq) < 1e-6  # inside a wide boundary layer the switching term is ~0


def test_filters_track_a_held_beta() -> None:
    f = CommandFilters(K, C.a23, 800.0, 0.9, 1e-3)
    for _ in range(100):
        f.advance(1.0, 2.0, 3.0)
    np.testing.assert_allclose(f.s[0:6:2], [1.0, 2.0, 3.0], rtol=1e-9)
    np.testing.assert_allclose(f.s[1:6:2], [0.0, 0.0, 0.0], atol=1e-9)
    A, B = filter_system(K, C.a23, 800.0, 0.9)
    assert np.all(np.linalg.eigvals(A).real < 0)


def test_coast_predicts_under_the_held_torque_not_the_pending_command(root) -> None:
    """A skipped period has no SYNC: the drive keeps the torque it applied at the last SYNC (the command of the
    sample before), and the latest command only acts from the next SYNC. The step's coast feeds its observer
    exactly that, and the next sample then feeds the pending command."""
    from flexrt.config import load_config
    from flexrt.control.runtime import build_control_step
    from flexrt.sim.closed_loop import simulate

    cfg = load_config(root / "config" / "default.yaml")
    a, b = build_control_step(cfg, "design_a"), build_control_step(cfg, "design_a")
    ys = simulate(cfg, "design_a", duration=0.06)["y"]  # what the link encoder reads in the reference run
    us = [a(k, float(ys[k])) for k in range(50)]
    for k in range(50):
        b(k, float(ys[k]))
    assert us[49] != us[48]  # the pending command differs from the held torque
    a.coast(50)
    a.coast(51)
    obs = b.observer
    for _ in range(2):
        obs.update(obs.xh[0], us[48])  # the torque applied at SYNC 49, still acting: no SYNC since
    np.testing.assert_array_equal(a.observer.xh, obs.xh)
    a(52, float(ys[52]))
    obs.use_gap(2)  # the first sample after two coasted periods: corrected with that gap's gains
    obs.update(float(ys[52]), us[49])  # SYNC 52 applied the pending command
    np.testing.assert_array_equal(a.observer.xh, obs.xh)


def test_beyond_bounds_catches_large_and_non_finite_values_on_both_backends() -> None:
    from flexrt.config import DivergenceConfig
    from flexrt.control.divergence import beyond_bounds
    from flexrt.ops import ARRAY, SCALAR

    div = DivergenceConfig(max_angle=100.0, max_rate=1e4, max_torque=1e6)
    sane = (1.0, -50.0, 1.0, 20.0)
    assert not beyond_bounds(sane, 0.5, div, SCALAR)
    for x, u in (((101.0, 0.0, 0.0, 0.0), 0.0), ((0.0, 0.0, 0.0, -2e4), 0.0), (sane, 2e6),
                 ((0.0, float("nan"), 0.0, 0.0), 0.0), (sane, float("inf"))):
        assert beyond_bounds(x, u, div, SCALAR), (x, u)
    xs = tuple(np.array([v, v, v]) for v in sane)
    us = np.array([0.0, np.nan, 3e6])
    np.testing.assert_array_equal(beyond_bounds(xs, us, div, ARRAY), [False, True, True])
