"""The co-simulation of the two FMUs against the in-process loop and the continuous-time reference."""

from __future__ import annotations

import numpy as np
import pytest

from mwip_cosim.master import CosimError, simulate
from mwip_cosim.reference.continuous import simulate_reference
from mwip_cosim.reference.inprocess import COLUMNS, simulate_inprocess
from mwip_cosim.scenario import CLOSED_LOOP, closed_loop_fmus, simulate_closed_loop
from mwip_cosim.scenario.metrics import late_max_abs

pytestmark = pytest.mark.integration


def test_fmus_reproduce_the_inprocess_loop_bit_for_bit(paper_cosim):
    """The FMUs run nothing but mwip.core: the FMI round trip changes no bit of the trajectory."""
    inproc = simulate_inprocess(1e-3, 30.0)
    for i, name in enumerate(COLUMNS):
        assert np.array_equal(paper_cosim[name], inproc[:, i]), name


def test_time_grid_is_exact(paper_cosim):
    """t_k = t0 + k h, never accumulated."""
    t = paper_cosim["time"]
    assert np.array_equal(t, 0.0 + np.arange(t.size) * 1e-3)


def test_precision_at_1ms_against_the_reference(paper_cosim, paper_reference):
    """Goal of issue 2: late max|theta_b| over 5-30 s at most 2x the continuous-time reference's.

    Bound on the whole trajectory: the sample-and-hold error is first order in h
    (see test_error_falls_as_h_goes_to_zero); at h = 1 ms it is below 1e-3 rad, i.e.
    below 1 % of the initial tilt, and below the late error of the reference itself times 2.5.
    """
    t = paper_cosim["time"]
    late = late_max_abs(t, paper_cosim["plant.theta_b"])
    late_ref = late_max_abs(t, paper_reference.columns["theta_b"])
    assert late <= 2.0 * late_ref
    err = np.max(np.abs(paper_cosim["plant.theta_b"] - paper_reference.columns["theta_b"]))
    assert err < 1e-3
    assert err < 2.5 * late_ref
    u_err = np.max(np.abs(paper_cosim["controller.u"] - paper_reference.columns["u"]))
    assert u_err < 0.02 * np.max(np.abs(paper_reference.columns["u"]))  # < 2 % of the peak torque


def test_stable_and_precise_at_4ms(fmus):
    """Goal of issue 2: stable at h = 4 ms with a late error <= 5e-3 rad."""
    result = simulate_closed_loop(fmus, step=4e-3, stop_time=30.0)
    assert result.completed and not result["plant.fallen"].any()
    assert late_max_abs(result["time"], result["plant.theta_b"]) <= 5e-3


@pytest.mark.slow
def test_error_falls_as_h_goes_to_zero(fmus):
    """max|theta_b - theta_b,ref| over 0-10 s falls with h at the observed order ~1 (zero-order hold of u)."""
    steps = [4e-3, 2e-3, 1e-3, 5e-4]
    t_ref = np.linspace(0.0, 10.0, 501)  # every 20 ms: on every grid
    ref = simulate_reference(t_ref).columns["theta_b"]
    errors = []
    for h in steps:
        result = simulate_closed_loop(fmus, step=h, stop_time=10.0)
        stride = round(20e-3 / h)
        errors.append(np.max(np.abs(result["plant.theta_b"][::stride] - ref)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print("h [s]:", steps, "error [rad]:", errors, "observed order:", orders)
    assert np.all(np.diff(errors) < 0)
    assert np.all((orders > 0.8) & (orders < 1.3)), orders


def test_jacobi_delays_u_by_one_step(fmus):
    """Jacobi reads u before the controller sees the new sample: u(t_1) uses the inputs of t_0."""
    gs = simulate_closed_loop(fmus, step=1e-3, stop_time=0.01)
    jac = simulate_closed_loop(fmus, step=1e-3, stop_time=0.01, algorithm="jacobi")
    assert gs["controller.u"][0] == jac["controller.u"][0]
    assert gs["plant.theta_b"][1] == jac["plant.theta_b"][1]  # same u over the first step
    assert gs["controller.u"][1] != jac["controller.u"][1]


def test_parameters_reach_the_fmus(fmus):
    """--set plant.theta_b0 moves the start; the controller's cubic follows the inputs at the start time."""
    r = simulate_closed_loop(fmus, step=1e-3, stop_time=0.01, parameters={"plant.theta_b0": "-0.05"})
    assert r["plant.theta_b"][0] == -0.05
    assert r["controller.v"][0] == -0.05
    assert r["controller.S"][0] == 0.0


def test_failed_step_stops_with_a_clear_message_and_keeps_rows(fmus, failing_plant_fmu, tmp_path):
    from mwip_cosim.master import simulate
    from mwip_cosim.scenario import CLOSED_LOOP

    out = tmp_path / "partial.csv"
    result = simulate(
        {"plant": failing_plant_fmu, "controller": fmus / "TsmcNdoController.fmu"},
        CLOSED_LOOP,
        stop_time=1.0,
        step_size=0.01,
        output=out,
    )
    assert not result.completed
    assert "plant: fmi2DoStep returned Error at t = 0.5 s: planted failure" in result.message
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert rows.shape[0] == 51 and rows[-1, 0] == pytest.approx(0.5)
    assert not np.isnan(rows).any()


def test_bad_parameter_is_refused_before_the_run(fmus):
    with pytest.raises(CosimError, match=r"invalid parameters: plant: parameter mb = -1.0 is out of range"):
        simulate_closed_loop(fmus, stop_time=0.01, parameters={"plant.mb": "-1"})


def test_bad_parameter_is_refused_by_the_fmu_with_fmi2error(fmus):
    """The generic master does not pre-check: the FMU itself refuses, with fmi2Error and the reason.

    The first call that needs the model is the master's read of the outputs in Initialization Mode.
    """
    with pytest.raises(
        CosimError,
        match=r"plant: fmi2GetReal returned Error at t = 0 s: parameter mb = -1.0 is out of range: "
        r"allowed \(0, inf\)",
    ):
        simulate(closed_loop_fmus(fmus), CLOSED_LOOP, stop_time=0.01, step_size=1e-3, parameters={"plant.mb": -1.0})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"step": 0.0}, "step size must be a positive"),
        ({"step": 3e-3, "stop_time": 0.01}, "whole number of steps"),
        ({"parameters": {"plant.nope": "1"}}, "plant has no variable 'nope'"),
        ({"parameters": {"plant.theta_b": "1"}}, "is a output, not a parameter"),
        ({"algorithm": "newton"}, "unknown algorithm"),
        ({"controller": "pid"}, "unknown controller"),
    ],
)
def test_setup_errors(fmus, kwargs, match):
    with pytest.raises(CosimError, match=match):
        simulate_closed_loop(fmus, **{"stop_time": 0.01, **kwargs})
