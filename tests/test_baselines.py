"""The baseline controllers (TSMC of ref. [14], reconstructed; LQR) in the core and as drop-in FMUs."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from strategies import LAW_POINTS

from mwip.core import (
    LQR_GAINS,
    NOMINAL,
    PAPER_INITIAL_STATE,
    TSMC_GAINS,
    accelerations,
    cubic_coefficients,
    inertia,
    nominal_body_dynamics,
    reference_trajectory,
    switching,
    tsmc_torque,
)
from mwip_cosim.scenario import simulate_closed_loop
from mwip_cosim.scenario.metrics import late_max_abs


@given(**LAW_POINTS)
def test_tsmc_gives_reaching_dynamics_on_the_nominal_plant(theta_b, omega_b, omega_w, t, theta0, omega0):
    """On the nominal frictionless plant (f = f^, b = b^, d = 0), S' = -K sat(S/phi), S' from eq. (4)."""
    g = TSMC_GAINS
    k = inertia(NOMINAL)
    ref = reference_trajectory(t, cubic_coefficients(theta0, omega0, g.Tf), g.Tf)
    u, S = tsmc_torque(k, theta_b, omega_b, ref, g.c, g.F_ratio, g.D, g.Gamma, g.phi)
    _, alpha_b = accelerations(k, 0.0, 0.0, theta_b, omega_w, omega_b, u)
    S_dot = alpha_b + g.c * omega_b - ref[2] - g.c * ref[1]
    f, _, A = nominal_body_dynamics(k, theta_b, omega_b)
    K = g.F_ratio * abs(f / A) + g.D + g.Gamma
    assert S_dot == pytest.approx(-K * switching(S, g.phi), abs=1e-8 * (1 + abs(u)))


@pytest.mark.integration
@pytest.mark.parametrize(("controller", "u0"), [("tsmc", None), ("lqr", -167.9356)])
def test_baselines_balance_the_paper_scenario(fmus, controller, u0):
    """Both baselines keep the body up; the paper ranks LQR worst and TSMC-NDO best in precision."""
    r = simulate_closed_loop(fmus, controller, stop_time=30.0, step=1e-3)
    assert r.completed and not r["plant.fallen"].any()
    late = late_max_abs(r["time"], r["plant.theta_b"])
    ndo = simulate_closed_loop(fmus, "tsmc-ndo", stop_time=30.0, step=1e-3)
    assert late > late_max_abs(ndo["time"], ndo["plant.theta_b"])
    if u0 is not None:
        assert r["controller.u"][0] == pytest.approx(u0, abs=1e-3)  # Fig. 5: u(0) = -168 N.m
    if controller == "lqr":
        K = (LQR_GAINS.K1, LQR_GAINS.K2, LQR_GAINS.K3)
        x = (r["plant.omega_w"][7], r["plant.theta_b"][7], r["plant.omega_b"][7])
        assert r["controller.u"][7] == pytest.approx(-sum(a * b for a, b in zip(K, x)), rel=1e-12)


@pytest.mark.integration
def test_tsmc_starts_on_the_surface(fmus):
    r = simulate_closed_loop(fmus, "tsmc", stop_time=0.01, step=1e-3)
    assert r["controller.S"][0] == 0.0
    assert r["controller.v"][0] == PAPER_INITIAL_STATE[2]
    assert r["controller.tau_d1_hat"][0] == r["controller.tau_d2_hat"][0] == 0.0
    assert math.isfinite(r["controller.u"][0])


@pytest.mark.integration
@pytest.mark.slow
def test_paper_comparison_on_cosimulated_results(fmus):
    """Issue 4, section 4: the ranking and the scales of the paper, measured on the co-simulations at 1 ms."""
    late = {}
    for controller in ("lqr", "tsmc", "tsmc-ndo"):
        r = simulate_closed_loop(fmus, controller, stop_time=30.0, step=1e-3)
        assert r.completed and not r["plant.fallen"].any(), controller  # all three keep the body up
        late[controller] = late_max_abs(r["time"], r["plant.theta_b"])
    assert late["lqr"] > late["tsmc"] > late["tsmc-ndo"]  # LQR has the largest steady error
    assert late["tsmc-ndo"] * 4 <= late["tsmc"]  # TSMC-NDO at least 4x smaller than TSMC
    assert 0.003 <= late["tsmc"] <= 0.015  # on Fig. 6's +-0.015 rad scale, and visibly so


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("controller", ["tsmc", "tsmc-ndo"])
def test_precision_improves_as_h_shrinks(fmus, controller):
    errors = []
    for h in (4e-3, 2e-3, 1e-3):
        r = simulate_closed_loop(fmus, controller, stop_time=30.0, step=h)
        errors.append(late_max_abs(r["time"], r["plant.theta_b"]))
    assert errors[0] > errors[1] > errors[2], errors
