"""TsmcNdoController.fmu on its own: feedthrough, start values, the once-per-step correction."""

from __future__ import annotations

import math

import pytest

from mwip.core import (
    NOMINAL,
    TSMC_NDO_GAINS,
    cubic_coefficients,
    disturbance_estimate,
    inertia,
    initial_observer_state,
    observer_trapezoid_step,
    reference_trajectory,
    tsmc_ndo_torque,
)

pytestmark = pytest.mark.integration
INPUTS = ("theta_w", "omega_w", "theta_b", "omega_b")
OUTPUTS = ("u", "S", "tau_d1_hat", "tau_d2_hat", "v")


def expected_outputs(x, t, a, z):
    """The outputs from the core functions, wired by hand: eqs. (13), (23), (25), (32)."""
    g = TSMC_NDO_GAINS
    ref = reference_trajectory(t, a, g.Tf)
    tau = disturbance_estimate(g.X, z, x[1], x[3])
    u, S = tsmc_ndo_torque(inertia(NOMINAL), x[2], x[3], ref, tau, g.c, g.gamma, g.d1, g.d2, g.phi)
    return [u, S, tau[0], tau[1], ref[0]]


def test_default_inputs_are_the_paper_initial_state(fmus, open_fmu):
    """The input start values are theta_b = -10 deg, the rest 0; u(0) is the law's torque for them."""
    ctrl = open_fmu(fmus / "TsmcNdoController.fmu")
    ctrl.start()
    assert ctrl.get(*INPUTS) == [0.0, 0.0, -10 * math.pi / 180, 0.0]
    u, S = ctrl.get("u", "S")
    assert S == 0.0  # S(0) = 0 by the cubic (33)
    assert u == pytest.approx(-83.268, abs=1e-3)


def test_feedthrough_and_single_correction(fmus, open_fmu):
    """u at t_k is computed from the inputs set at t_k, and z is corrected exactly once per step."""
    g = TSMC_NDO_GAINS
    ctrl = open_fmu(fmus / "TsmcNdoController.fmu")
    x0 = (0.0, 0.1, -0.12, 0.05)
    ctrl.start(**dict(zip(INPUTS, x0)))
    a = cubic_coefficients(x0[2], x0[3], g.Tf)
    z = initial_observer_state(g.X, x0[1], x0[3])
    assert ctrl.get(*OUTPUTS) == expected_outputs(x0, 0.0, a, z)
    h, prev = 1e-3, x0
    for k, x in enumerate([(0.0, 0.11, -0.118, 0.06), (0.0, 0.12, -0.117, 0.07), (0.0, 0.1, -0.1, 0.0)]):
        u_prev = ctrl.get("u")[0]
        ctrl.step(k * h, h)
        ctrl.set(**dict(zip(INPUTS, (9.0, 9.0, 0.9, 9.0))))  # a wrong sample, read, then overwritten
        ctrl.get(*OUTPUTS)
        ctrl.set(**dict(zip(INPUTS, x)))
        sample0, sample1 = (prev[2], prev[1], prev[3]), (x[2], x[1], x[3])
        z = observer_trapezoid_step(inertia(NOMINAL), g.X, sample0, sample1, u_prev, z, h)
        want = expected_outputs(x, (k + 1) * h, a, z)
        assert ctrl.get(*OUTPUTS) == want
        assert ctrl.get(*OUTPUTS) == want  # reading again changes nothing
        prev = x


@pytest.mark.parametrize("later", [(0.0, 0.0, 0.3, 0.0), (0.0, 0.0, 0.0, 0.0)], ids=["other-state", "zeros"])
def test_initial_values_are_latched_at_exit_initialization(fmus, open_fmu, later):
    """Inputs set after exitInitializationMode move neither v(t) nor z(0): FMI fixes initial values there.

    Zeros are what a master that feeds 0.0 to every input at its first step (fmpy's ``simulate_ssp``) sets;
    another state what a master that steps the plant first hands to the controller's first step.
    """
    g = TSMC_NDO_GAINS
    ctrl = open_fmu(fmus / "TsmcNdoController.fmu")
    x0 = (0.0, 0.1, -0.2, 0.05)
    ctrl.start(**dict(zip(INPUTS, x0)))
    ctrl.set(**dict(zip(INPUTS, later)))  # before the first step, after initialization
    a = cubic_coefficients(x0[2], x0[3], g.Tf)
    z0 = initial_observer_state(g.X, x0[1], x0[3])
    assert ctrl.get(*OUTPUTS) == expected_outputs(later, 0.0, a, z0)
    ctrl.step(0.0, 1e-3)
    ctrl.set(theta_b=0.25)
    assert ctrl.get("v")[0] == reference_trajectory(1e-3, a, g.Tf)[0]


def test_x0_is_taken_again_after_a_start_frozen_from_zeros(fmus, open_fmu):
    """A master that wrote 0 before initialization and sets the plant's outputs only after it: x(0) (the cubic
    and z(0)) comes from the first of them, and the outputs read then already use it (u is what is held)."""
    g = TSMC_NDO_GAINS
    ctrl = open_fmu(fmus / "TsmcNdoController.fmu")
    ctrl.start(**dict(zip(INPUTS, (0.0, 0.0, 0.0, 0.0))))
    x1 = (0.0, 0.01, -0.17, 0.02)
    ctrl.set(**dict(zip(INPUTS, x1)))
    a = cubic_coefficients(x1[2], x1[3], g.Tf)
    assert ctrl.get(*OUTPUTS) == expected_outputs(x1, 0.0, a, initial_observer_state(g.X, x1[1], x1[3]))
    ctrl.step(0.0, 1e-3)
    assert ctrl.get("v")[0] == reference_trajectory(1e-3, a, g.Tf)[0]
    # Once: inputs changed later are samples.
    ctrl.set(theta_b=0.1)
    ctrl.step(1e-3, 1e-3)
    assert ctrl.get("v")[0] == reference_trajectory(2e-3, a, g.Tf)[0]


def test_initial_values_follow_the_inputs_in_initialization_mode(fmus, open_fmu):
    """In Initialization Mode the outputs follow the inputs: a master can solve the initial exchange."""
    g = TSMC_NDO_GAINS
    ctrl = open_fmu(fmus / "TsmcNdoController.fmu")
    ctrl.fmu.setupExperiment(startTime=0.0)
    ctrl.fmu.enterInitializationMode()
    for x in [(0.0, 0.0, -0.1, 0.0), (0.0, 0.2, 0.15, -0.3)]:
        ctrl.set(**dict(zip(INPUTS, x)))
        a = cubic_coefficients(x[2], x[3], g.Tf)
        assert ctrl.get(*OUTPUTS) == expected_outputs(x, 0.0, a, initial_observer_state(g.X, x[1], x[3]))
    ctrl.fmu.exitInitializationMode()
