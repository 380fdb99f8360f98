"""The plant math (eqs. 3-5) against physics that does not use its formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mwip.core import (
    NOMINAL,
    TRUE,
    accelerations,
    det_mass_matrix,
    inertia,
    inverse_mass_matrix,
    mass_matrix,
    plant_advance,
    rk4_step,
)
from mwip.core.components import PlantModel


def lagrange_energy(p, state):
    """Kinetic plus potential energy of the wheel-body system (Lagrange form, eq. 1), written from scratch.

    Wheel: rolling without slip, translation r theta_w. Body: point mass mb at distance l
    from the axle plus inertia Ib. Height of the centre of gravity: l cos(theta_b).
    """
    _, wd, tb, bd = state
    x_dot = p.r * wd  # axle speed
    v2_body = x_dot**2 + (p.l * bd) ** 2 + 2 * x_dot * p.l * bd * math.cos(tb)
    kinetic = 0.5 * (p.mw * x_dot**2 + p.Iw * wd**2 + p.mb * v2_body + p.Ib * bd**2)
    return kinetic + p.mb * p.g * p.l * math.cos(tb)


@pytest.mark.parametrize("params", [TRUE, NOMINAL], ids=["true", "nominal"])
def test_energy_balance_without_friction(params):
    """With Dw = Db = 0 and a constant torque u, E(T) - E(0) = u (d theta_w - d theta_b).

    The motor torque acts between wheel and body, so its power is u (omega_w - omega_b); the
    paper's eq. (4) is the Lagrange model with its rows added, which must keep this balance.
    """
    k = inertia(params)
    u = 3.7
    state = (0.0, 0.4, 0.3, -0.8)
    e0 = lagrange_energy(params, state)
    start = state
    h = 1e-3
    for i in range(1000):
        state = rk4_step(k, 0.0, 0.0, i * h, state, h, u, (0.0, 0.0, 0.0, 0.0))
    work = u * ((state[0] - start[0]) - (state[2] - start[2]))
    e1 = lagrange_energy(params, state)
    assert abs(e1 - e0 - work) < 1e-9 * (abs(e0) + abs(work))


def test_friction_dissipates():
    """With friction and no torque, the energy never increases."""
    k = inertia(TRUE)
    state = (0.0, 2.0, 0.05, 0.5)
    energy = [lagrange_energy(TRUE, state)]
    for i in range(2000):
        state = rk4_step(k, TRUE.Dw, TRUE.Db, i * 1e-3, state, 1e-3, 0.0, (0.0, 0.0, 0.0, 0.0))
        energy.append(lagrange_energy(TRUE, state))
    assert np.all(np.diff(energy) <= 1e-9)


@given(theta_b=st.floats(-math.pi, math.pi))
def test_inverse_mass_matrix_residual(theta_b):
    """M^-1 of eq. (18) times M of eq. (4) is the identity, and det M is A of eq. (17)."""
    k = inertia(NOMINAL)
    c = math.cos(theta_b)
    M = np.array(mass_matrix(k, c)).reshape(2, 2)
    Minv = np.array(inverse_mass_matrix(k, c)).reshape(2, 2)
    assert np.allclose(Minv @ M, np.eye(2), atol=1e-12)
    assert det_mass_matrix(k, c) == pytest.approx(np.linalg.det(M), rel=1e-12)


@given(
    theta_b=st.floats(-1.5, 1.5),
    omega_w=st.floats(-10, 10),
    omega_b=st.floats(-10, 10),
    torque=st.floats(-500, 500),
)
def test_accelerations_solve_eq4(theta_b, omega_w, omega_b, torque):
    """The accelerations satisfy the residual of eq. (4) written with numpy, term by term."""
    p = TRUE
    k = inertia(p)
    aw, ab = accelerations(k, p.Dw, p.Db, theta_b, omega_w, omega_b, torque)
    c, s = math.cos(theta_b), math.sin(theta_b)
    M = np.array([[k.m11, k.m12 * c], [k.m11 + k.m12 * c, k.m22 + k.m12 * c]])
    N = np.array([-k.m12 * omega_b**2 * s, -k.Gb * s - k.m12 * omega_b**2 * s])
    F = np.array([(p.Dw + p.Db) * omega_w - p.Db * omega_b, p.Dw * omega_w])
    residual = M @ [aw, ab] + N + F - [torque, 0.0]
    assert np.allclose(residual, 0.0, atol=1e-9 * (1 + abs(torque) + k.Gb))


def test_fall_is_located_and_frozen():
    """An uncontrolled body falls: theta_b stops at exactly -pi/2 with zero velocities, never beyond."""
    plant = PlantModel(TRUE, (0.0, 0.0, -0.3, 0.0), (0.0, 2.0, 0.0), 1e-3)
    t, h = 0.0, 0.01
    for _ in range(500):
        plant.step(t, h, 0.0)
        t += h
        assert abs(plant.state[2]) <= math.pi / 2
        assert all(math.isfinite(x) for x in plant.state)
    assert plant.fallen
    assert plant.state[2] == -math.pi / 2
    assert plant.state[1] == plant.state[3] == 0.0
    assert 0.0 < plant.t_fall < t


def test_substeps_are_equal_and_cover_the_step():
    """plant_advance with n substeps equals n RK4 steps of h/n."""
    k = inertia(TRUE)
    state = (0.1, 0.2, -0.1, 0.3)
    dist = (100.0, 2.0, math.pi / 2, 1.5)
    got, t_fall = plant_advance(k, TRUE.Dw, TRUE.Db, 0.2, state, 1e-3, 5.0, dist, 2.6e-4)
    want = state
    for i in range(4):  # ceil(1e-3 / 2.6e-4) = 4
        want = rk4_step(k, TRUE.Dw, TRUE.Db, 0.2 + i * 2.5e-4, want, 2.5e-4, 5.0, dist)
    assert t_fall is None
    assert got == want
