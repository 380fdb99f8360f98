"""The status rule of docs/errors.md (#status-rule), row by row, through the built FMUs.

Each test drives an FMU through fmpy's raw FMI functions (``_functions``: the status as the FMU returned
it, never turned into an exception) and reads what the FMU logged through fmpy's default logger, which
prints ``[STATUS] message``: the status returned and the message logged with it must agree with the row.
"""

from __future__ import annotations

import math
from ctypes import c_double, c_uint

import pytest

pytestmark = pytest.mark.integration

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
LABEL = {OK: "OK", WARNING: "WARNING", DISCARD: "DISCARD", ERROR: "ERROR"}
#: The largest supported communication steps [s] (docs/errors.md, the controllers' max_stable_step).
SUPPORTED_STEP = {"TsmcNdoController": 0.0769, "TsmcController": 0.0656}


def call(handle, function: str, *args) -> int:
    """The status of the FMI function ``function`` on the handle's instance."""
    return handle.fmu._functions[function](handle.fmu.component, *args)


def set_real(handle, name: str, value: float) -> int:
    return call(handle, "fmi2SetReal", (c_uint * 1)(handle.vr[name]), 1, (c_double * 1)(value))


def do_step(handle, t: float, h: float) -> int:
    return call(handle, "fmi2DoStep", t, h, 1)


def logged(capsys) -> list[tuple[str, str]]:
    """(status label, message) of every message logged since the last call."""
    out = capsys.readouterr().out
    return [(line[1 : line.index("]")], line[line.index("]") + 2 :]) for line in out.splitlines() if line[:1] == "["]


def test_a_fall_is_a_warning_once_in_the_step_it_happens_then_ok(fmus, open_fmu, capsys):
    plant = open_fmu(fmus / "MwipPlant.fmu")
    plant.start(theta_b0=1.5, omega_b0=2.0)  # leaning far over, falling further
    logged(capsys)
    statuses, fallen = [], []
    for k in range(100):
        statuses.append(do_step(plant, k * 0.01, 0.01))
        fallen.append(plant.get("fallen")[0])
    assert fallen[-1] == 1.0, "the body did not fall"
    fall = fallen.index(1.0)
    assert statuses == [OK] * fall + [WARNING] + [OK] * (len(statuses) - fall - 1), statuses
    messages = logged(capsys)
    assert len(messages) == 1 and messages[0][0] == "WARNING", messages
    assert messages[0][1].startswith("the body has fallen: theta_b reached +1.570796 rad"), messages


@pytest.mark.parametrize("model", sorted(SUPPORTED_STEP))
def test_a_step_above_the_supported_step_is_a_warning_once(fmus, open_fmu, capsys, model):
    limit = SUPPORTED_STEP[model]
    controller = open_fmu(fmus / f"{model}.fmu")
    controller.start()
    logged(capsys)
    assert do_step(controller, 0.0, limit) == OK  # the supported step itself
    assert logged(capsys) == []
    above = 1.05 * limit
    assert do_step(controller, limit, above) == WARNING
    assert logged(capsys) == [
        (
            "WARNING",
            f"communication step h = {above!r} s exceeds {limit!r} s, the largest step found stable on the "
            "paper's scenario: the closed loop may be unstable",
        )
    ]
    assert do_step(controller, limit + above, above) == OK  # once per instance
    assert logged(capsys) == []


@pytest.mark.parametrize("model", ["MwipPlant", "LqrController"])
def test_the_plant_and_the_lqr_controller_have_no_step_limit(fmus, open_fmu, capsys, model):
    fmu = open_fmu(fmus / f"{model}.fmu")
    fmu.start()
    logged(capsys)
    assert do_step(fmu, 0.0, 0.5) == OK
    assert logged(capsys) == []


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize(("model", "name", "kept"), [("MwipPlant", "u", 0.0), ("TsmcNdoController", "theta_b", None)])
def test_a_non_finite_input_is_an_error_and_is_not_taken(fmus, open_fmu, capsys, model, name, kept, value):
    fmu = open_fmu(fmus / f"{model}.fmu")
    fmu.start()
    logged(capsys)
    assert set_real(fmu, name, value) == ERROR
    messages = logged(capsys)
    assert len(messages) == 1 and messages[0][0] == "ERROR", messages
    assert messages[0][1].startswith(f"input {name} = {value!r} refused: allowed finite values; kept "), messages
    if kept is not None:
        assert messages[0][1].endswith(f"kept {kept!r}"), messages


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("mb", -1.0, "parameter mb = -1.0 is out of range: allowed (0, inf)"),
        ("Ib", math.inf, "parameter Ib = inf is not finite"),
        ("max_substep", math.nan, "parameter max_substep = nan is not finite"),
    ],
)
def test_a_refused_parameter_is_an_error_at_the_end_of_initialization_and_no_step_is_computed(
    fmus, open_fmu, capsys, name, value, message
):
    plant = open_fmu(fmus / "MwipPlant.fmu")
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    assert set_real(plant, name, value) == OK  # stored; checked with the final parameters
    logged(capsys)
    assert call(plant, "fmi2ExitInitializationMode") == ERROR
    messages = logged(capsys)
    assert messages and all(label == "ERROR" for label, _ in messages), messages
    assert any(text.startswith(message) for _, text in messages), messages
    # The instance is in the error state (FMI 2.0 section 4.2.4): nothing is stepped until fmi2Reset.
    assert do_step(plant, 0.0, 1e-3) == ERROR
    assert logged(capsys) == [
        (
            "ERROR",
            "fmi2DoStep: not allowed in state error (after fmi2Error: fmi2SetFMUstate, fmi2Reset or "
            "fmi2FreeInstance), FMI 2.0 section 4.2.4; nothing was changed",
        )
    ]


def test_a_fixed_parameter_set_after_initialization_is_an_error_and_keeps_its_value(fmus, open_fmu, capsys):
    plant = open_fmu(fmus / "MwipPlant.fmu")
    plant.start()
    logged(capsys)
    assert set_real(plant, "mb", 300.0) == ERROR
    assert logged(capsys) == [("ERROR", "parameter mb is fixed: it cannot change after initialization (kept 310.6)")]


@pytest.mark.parametrize(("t", "h"), [(0.0, 0.0), (0.0, -1e-3), (0.0, math.nan), (0.0, math.inf), (math.nan, 1e-3)])
@pytest.mark.parametrize("model", ["MwipPlant", "TsmcNdoController"])
def test_a_step_that_is_not_finite_and_positive_is_an_error_and_changes_nothing(fmus, open_fmu, capsys, model, t, h):
    fmu = open_fmu(fmus / f"{model}.fmu")
    fmu.start()
    before = fmu.get(*(v.name for v in fmu.md.modelVariables if v.causality == "output"))
    logged(capsys)
    assert do_step(fmu, t, h) == ERROR
    assert logged(capsys) == [
        (
            "ERROR",
            f"fmi2DoStep(t={t:.17g}, h={h:.17g}) refused: the communication step must be finite and > 0, "
            "the time finite (FMI 2.0 section 4.2.2)",
        )
    ]
    assert call(fmu, "fmi2Reset") == OK  # an instance that returned fmi2Error is reset, then runs again
    fmu.start()
    assert fmu.get(*(v.name for v in fmu.md.modelVariables if v.causality == "output")) == before
    assert do_step(fmu, 0.0, 1e-3) == OK
