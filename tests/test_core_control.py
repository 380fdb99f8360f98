"""The observer, the cubic and the law (eqs. 13-34) against what they must achieve."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st
from strategies import LAW_POINTS

from mwip.core import (
    NOMINAL,
    TSMC_NDO_GAINS,
    TsmcGains,
    accelerations,
    cubic_coefficients,
    inertia,
    initial_observer_state,
    nominal_body_dynamics,
    observer_gain,
    observer_rhs,
    observer_trapezoid_step,
    reference_trajectory,
    sat,
    sliding_surface,
    switching,
    switching_gain,
    tsmc_ndo_torque,
)
from mwip.core.components import TsmcController, TsmcNdoController
from mwip_cosim.reference.inprocess import COLUMNS, simulate_inprocess


@given(theta0=st.floats(-1.5, 1.5), omega0=st.floats(-5, 5), Tf=st.floats(0.1, 5))
def test_cubic_boundary_conditions(theta0, omega0, Tf):
    """v(0) = theta_b(0), v'(0) = omega_b(0), v(Tf) = v'(Tf) = 0 (eq. 33), and v = 0 after Tf (eq. 32)."""
    a = cubic_coefficients(theta0, omega0, Tf)
    v0, vd0, _ = reference_trajectory(0.0, a, Tf)
    vT, vdT, _ = reference_trajectory(Tf, a, Tf)
    assert v0 == theta0 and vd0 == omega0
    assert abs(vT) < 1e-12 * (1 + abs(theta0) + abs(omega0) * Tf)
    assert abs(vdT) < 1e-12 * (1 + abs(theta0) / Tf + abs(omega0))
    assert reference_trajectory(Tf * 1.0001, a, Tf) == (0.0, 0.0, 0.0)
    # v'' is the derivative of v' (finite difference inside (0, Tf))
    t, dt = 0.4 * Tf, 1e-6 * Tf
    fd = (reference_trajectory(t + dt, a, Tf)[1] - reference_trajectory(t - dt, a, Tf)[1]) / (2 * dt)
    assert fd == pytest.approx(reference_trajectory(t, a, Tf)[2], rel=1e-5, abs=1e-6)


@given(theta0=st.floats(-1.5, 1.5), omega0=st.floats(-5, 5), t=st.floats(0, 30))
def test_cubic_off_with_tf_zero(theta0, omega0, t):
    """Tf = 0 switches the augmenting function off: v = v' = v'' = 0 from t = 0 on (eq. 33's documented limit)."""
    a = cubic_coefficients(theta0, omega0, 0.0)
    assert reference_trajectory(t, a, 0.0) == (0.0, 0.0, 0.0)


def test_sat_and_sgn():
    assert [sat(x) for x in (-3.0, -0.5, 0.0, 0.5, 3.0)] == [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert switching(0.02, 0.05) == pytest.approx(0.4)
    assert [switching(x, 0.0) for x in (-1e-9, 0.0, 1e-9)] == [-1.0, 0.0, 1.0]


@given(**LAW_POINTS, tau_ex=st.floats(-200, 200), phi=st.sampled_from([0.0, 0.05]))
def test_law_gives_reaching_dynamics_on_the_nominal_plant(theta_b, omega_b, omega_w, t, theta0, omega0, tau_ex, phi):
    """With the true plant equal to the nominal one and an exact estimate, A S' = -k sw(S).

    S' is computed from the plant's own acceleration (eq. 4), not from eq. (29): for the
    nominal frictionless plant the lumped disturbance is tau_d = (tau_ex, 0) exactly
    (eq. 7), so with tau_d_hat = tau_d the law (25) must leave only the switching term.
    """
    g = TSMC_NDO_GAINS
    k_hat = inertia(NOMINAL)
    a = cubic_coefficients(theta0, omega0, g.Tf)
    ref = reference_trajectory(t, a, g.Tf)
    u, S = tsmc_ndo_torque(k_hat, theta_b, omega_b, ref, (tau_ex, 0.0), g.c, g.gamma, g.d1, g.d2, g.phi if phi else 0.0)
    _, alpha_b = accelerations(k_hat, 0.0, 0.0, theta_b, omega_w, omega_b, u + tau_ex)
    S_dot = alpha_b + g.c * omega_b - ref[2] - g.c * ref[1]
    _, D2, A = nominal_body_dynamics(k_hat, theta_b, omega_b)
    k = switching_gain(k_hat.m11, D2, g.gamma, g.d1, g.d2)
    assert S == sliding_surface(theta_b, omega_b, ref[0], ref[1], g.c)
    assert A * S_dot == pytest.approx(-k * switching(S, phi and g.phi), abs=1e-7 * (1 + abs(u) * A))


def test_observer_recovers_a_constant_disturbance():
    """Nominal = true plant, no friction, constant tau_ex: tau_d = (tau_ex, 0) (eq. 7), tau_d_hat -> tau_d (eq. 12)."""
    frictionless = NOMINAL
    out = simulate_inprocess(1e-3, 3.0, plant=frictionless, disturbance=(40.0, 0.0, math.pi / 2))
    i1, i2 = COLUMNS.index("controller.tau_d1_hat"), COLUMNS.index("controller.tau_d2_hat")
    assert out[-1, i1] == pytest.approx(40.0, abs=1e-6)
    assert abs(out[-1, i2]) < 1e-6
    assert abs(out[0, i1]) == 0.0  # tau_d_hat(0) = 0 by construction


def test_trapezoid_is_second_order():
    """For held samples, the trapezoid step's local error against the exact exponential falls as h^3."""
    g = TSMC_NDO_GAINS
    k_hat = inertia(NOMINAL)
    sample, u, z0 = (-0.1, 0.3, 0.2), 12.0, (5.0, -3.0)
    L = np.array(observer_gain(k_hat, g.X, math.cos(sample[0]))).reshape(2, 2)
    dz0 = np.array(observer_rhs(k_hat, g.X, *sample, u, z0))
    # z' = L (w - z) with w fixed: z(h) = w + expm(-L h) (z0 - w), w = z0 + L^-1 z'(0)
    w = np.array(z0) + np.linalg.solve(L, dz0)
    errors = []
    for h in (1e-3, 5e-4, 2.5e-4):
        exact = w + scipy.linalg.expm(-L * h) @ (np.array(z0) - w)
        errors.append(np.max(np.abs(np.array(observer_trapezoid_step(k_hat, g.X, sample, sample, u, z0, h)) - exact)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 2.8), orders  # local error O(h^3): order 3 per step


def test_controller_correction_is_idempotent():
    """Reading the outputs many times, or setting the inputs again, never changes the trajectory."""
    g = TSMC_NDO_GAINS
    a = TsmcNdoController(NOMINAL, g, inputs=(0.0, 0.0, -0.17, 0.0))
    b = TsmcNdoController(NOMINAL, g, inputs=(0.0, 0.0, -0.17, 0.0))
    rng = np.random.default_rng(1)
    for k in range(50):
        x = (0.0, *rng.normal(0.0, 0.2, 3))
        for i, v in enumerate(x):
            a.set_input(i, v)
            b.set_input(i, v + 1.0)  # a wrong value first ...
        b.outputs()
        for i, v in enumerate(x):
            b.set_input(i, v)  # ... then the right one, read three times
        assert a.outputs() == b.outputs() == b.outputs() == b.outputs()
        a.step(k * 1e-3, 1e-3)
        b.step(k * 1e-3, 1e-3)


def test_x0_is_taken_again_only_after_a_start_frozen_from_zeros():
    """The start frozen at initialization is kept unless it was all zero and non-zero inputs come before the
    first step ends; then the cubic, z(0) and the torque read are all from those inputs, once."""
    g = TSMC_NDO_GAINS
    x0, x1, zeros = (0.0, 0.1, -0.17, 0.05), (0.0, 0.12, -0.16, 0.04), (0.0, 0.0, 0.0, 0.0)

    def first_step(at_init, at_step):
        c = TsmcNdoController(NOMINAL, g, inputs=at_init)
        c.start()
        for i, v in enumerate(at_step):
            c.set_input(i, v)
        u = c.outputs()[0]
        c.step(0.0, 1e-3)
        later = TsmcNdoController(NOMINAL, g)
        later.restore(json.loads(json.dumps(c.snapshot())))  # what a saved FMU state carries
        assert later.start_inputs == c.start_inputs
        return c.start_inputs, c.coefficients, c.last_step[1] == u, c.last_step[2]

    def latched(x):
        return x, cubic_coefficients(x[2], x[3], g.Tf), True, initial_observer_state(g.X, x[1], x[3])

    assert first_step(x0, x0) == latched(x0)  # our master: the same inputs
    assert first_step(x0, zeros) == latched(x0)  # fmpy's SSP master: zeros at the first step are no state
    assert first_step(x0, x1) == latched(x0)  # a master that steps the plant first: x(t1) is a sample
    assert first_step(zeros, x1) == latched(x1)  # zeros before initialization: x(0) from the first state
    # Once: a later change is a sample.
    c = TsmcNdoController(NOMINAL, g, inputs=zeros)
    c.start()
    c.set_input(2, -0.17)
    c.step(0.0, 1e-3)
    c.set_input(2, 0.3)
    c.step(1e-3, 1e-3)
    assert c.start_inputs == (0.0, 0.0, -0.17, 0.0)


def test_the_tsmc_baseline_takes_x0_again_after_a_start_frozen_from_zeros():
    """The rule is the shared controller's: the TSMC of ref. [14] designs its cubic from the first state too."""
    gains = TsmcGains()
    c = TsmcController(NOMINAL, gains, inputs=(0.0, 0.0, 0.0, 0.0))
    c.start()
    c.set_input(2, -0.17)
    c.step(0.0, 1e-3)
    assert c.coefficients == cubic_coefficients(-0.17, 0.0, gains.Tf)
