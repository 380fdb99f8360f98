"""MwipPlant.fmu on its own: one-step accuracy, the disturbance, the fall."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mwip.core import TRUE, external_torque, inertia, plant_derivatives

pytestmark = pytest.mark.integration

STATE = ("theta_w", "omega_w", "theta_b", "omega_b")


@pytest.mark.parametrize(
    ("x0", "u", "t0"),
    [
        ((0.0, 0.0, -10 * math.pi / 180, 0.0), -83.27, 0.0),
        ((1.3, -2.0, 0.4, 1.5), 150.0, 0.7),
        ((-0.5, 4.0, -1.2, -3.0), -400.0, 12.345),
    ],
)
def test_one_step_matches_solve_ivp(fmus, open_fmu, x0, u, t0):
    """Over one 1 ms step the FMU agrees with DOP853 at rtol 1e-12 to 1e-9 rad (issue requirement)."""
    plant = open_fmu(fmus / "MwipPlant.fmu")
    plant.start(start_time=t0, **{f"{n}0": v for n, v in zip(STATE, x0)})
    plant.set(u=u)
    plant.step(t0, 1e-3)
    got = np.array(plant.get(*STATE))
    k = inertia(TRUE)

    def rhs(t, x):
        return plant_derivatives(k, TRUE.Dw, TRUE.Db, tuple(x), u + external_torque(t, 100.0, 2.0, math.pi / 2))

    ref = solve_ivp(rhs, (t0, t0 + 1e-3), x0, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    assert np.max(np.abs(got - ref)) <= 1e-9


def test_tau_ext_adds_to_the_disturbance(fmus, open_fmu):
    """tau_ext acts exactly like extra motor torque (both enter row 1 of eq. 4)."""
    a, b = open_fmu(fmus / "MwipPlant.fmu", "a"), open_fmu(fmus / "MwipPlant.fmu", "b")
    a.start()
    b.start()
    a.set(u=10.0, tau_ext=5.0)
    b.set(u=15.0)
    for k in range(20):
        a.step(k * 1e-3, 1e-3)
        b.step(k * 1e-3, 1e-3)
    assert a.get(*STATE) == b.get(*STATE)


def test_uncontrolled_plant_falls_cleanly(fmus, open_fmu):
    """u = 0: the body falls; fallen goes from 0 to 1, theta_b stays at exactly -pi/2, nothing is NaN."""
    plant = open_fmu(fmus / "MwipPlant.fmu")
    plant.start()
    fallen_vr = plant.vr["fallen"]
    seen = []
    for k in range(3000):
        plant.step(k * 1e-3, 1e-3)
        x = plant.get(*STATE)
        assert all(math.isfinite(v) for v in x) and abs(x[2]) <= math.pi / 2
        seen.append(plant.fmu.getReal([fallen_vr])[0])  # a Real 0/1: every master can read it
    assert seen[0] == 0.0 and seen[-1] == 1.0 and set(seen) == {0.0, 1.0}
    assert plant.get("theta_b")[0] == -math.pi / 2
    assert plant.get("omega_w", "omega_b") == [0.0, 0.0]


def test_substep_parameter_refines_the_solution(fmus, open_fmu):
    """A 20 ms step with max_substep = 1 ms is closer to the solve_ivp solution than one RK4 step of 20 ms."""
    k = inertia(TRUE)
    x0, h = (0.0, 0.0, 0.3, 0.0), 0.02

    def rhs(t, x):
        return plant_derivatives(k, TRUE.Dw, TRUE.Db, tuple(x), external_torque(t, 100.0, 2.0, math.pi / 2))

    ref = solve_ivp(rhs, (0, h), x0, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    errors = {}
    for sub in (1e-3, 0.02):
        plant = open_fmu(fmus / "MwipPlant.fmu", f"p{sub}")
        plant.start(theta_b0=0.3, max_substep=sub)
        plant.step(0.0, h)
        errors[sub] = np.max(np.abs(np.array(plant.get(*STATE)) - ref))
    assert errors[1e-3] < 1e-9 < errors[0.02]
