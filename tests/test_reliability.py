"""Bad input refused with fmi2Error and one readable log line, never NaN, never a crash (issue: reliability).

Every FMU runs in its own subprocess (``fmi_probe.py``), driven through raw
FMI calls, as a foreign host would drive it.
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import read_model_description

from mwip.core import NOMINAL, inertia
from mwip.core.params import Inertia
from mwip.core.validation import PROBLEMS, nominal_model_problems

pytestmark = pytest.mark.integration
HERE = Path(__file__).resolve().parent
FMUS = ("MwipPlant", "TsmcNdoController", "TsmcController", "LqrController")
OK, WARNING, DISCARD, ERROR, FATAL = range(5)


def probe(fmu: Path, *calls) -> list[dict]:
    p = subprocess.run(
        [sys.executable, str(HERE / "fmi_probe.py"), str(fmu), json.dumps(calls)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, f"the FMU host died: {p.returncode}\n{p.stdout}\n{p.stderr}"
    return json.loads(p.stdout.strip().splitlines()[-1])


def parameters(fmus: Path, model: str) -> dict[str, float]:
    md = read_model_description(str(fmus / f"{model}.fmu"))
    return {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}


@pytest.mark.parametrize(
    ("model", "name", "value", "allowed"),
    [
        ("MwipPlant", "mb", -310.6, "allowed (0, inf)"),
        ("MwipPlant", "r", 0.0, "allowed (0, inf)"),
        ("MwipPlant", "Ib", math.inf, "is not finite"),
        ("MwipPlant", "max_substep", 0.0, "allowed (0, inf)"),
        ("MwipPlant", "theta_b0", 2.0, "allowed (-pi/2, pi/2)"),
        ("TsmcNdoController", "phi", 0.0, "allowed (0, inf)"),
        ("TsmcNdoController", "gamma", -3.0, "allowed (0, inf)"),
        ("TsmcNdoController", "Tf", -0.5, "allowed [0, inf)"),
        ("TsmcNdoController", "c", 0.0, "allowed (0, inf)"),
        ("TsmcNdoController", "c2", -1.0, "allowed [0, inf)"),
        ("TsmcNdoController", "mb", -1.0, "allowed (0, inf)"),
        ("TsmcController", "phi", 0.0, "allowed (0, inf)"),
        ("TsmcController", "Tf", -1.0, "allowed [0, inf)"),
        ("LqrController", "K2", math.nan, "is not finite"),
    ],
)
def test_bad_parameter_gives_fmi2error_and_one_line_naming_it(fmus, model, name, value, allowed):
    """fmi2ExitInitializationMode refuses; the instance is then in the error state (FMI 2.0, 4.2.4): no step."""
    result = probe(fmus / f"{model}.fmu", ["set", {name: value}], ["init"], ["step", 0.0, 1e-3], ["get", []])
    init, step, get = result[1], result[2], result[3]
    assert init["status"] == ERROR
    assert len(init["log"]) == 1
    line = init["log"][0]
    assert f"parameter {name} = {value!r}" in line and allowed in line
    assert step["status"] == ERROR and step["log"][0].startswith("fmi2DoStep: not allowed in state error")
    assert all(isinstance(v, float) for v in get["values"]), get  # finite, never NaN
    assert FATAL not in {r["status"] for r in result}


def test_singular_observer_gain_is_refused(fmus):
    result = probe(fmus / "TsmcNdoController.fmu", ["set", {"c1": 1.0, "c2": 2.0, "c3": 2.0, "c4": 4.0}], ["init"])
    assert result[1]["status"] == ERROR
    assert "is singular" in result[1]["log"][0] and "[[1.0, 2.0], [2.0, 4.0]]" in result[1]["log"][0]


@pytest.mark.parametrize("model", FMUS)
def test_every_parameter_is_checked(fmus, model):
    """NaN in any parameter is named: the check covers the whole model description."""
    defaults = parameters(fmus, model)
    assert PROBLEMS[model](defaults) == []
    for name in defaults:
        problems = PROBLEMS[model]({**defaults, name: math.nan})
        assert any(f"parameter {name} = nan" in p for p in problems), name


def test_nominal_model_whose_a_or_d2_vanishes_is_refused():
    k = inertia(NOMINAL)
    assert nominal_model_problems(k) == []
    bad_a = Inertia(m11=k.m11, m12=math.sqrt(k.m11 * k.m22) * 1.01, m22=k.m22, Gb=k.Gb)
    assert any("A = det M" in p and "falls to -" in p for p in nominal_model_problems(bad_a))
    bad_d2 = Inertia(m11=k.m11, m12=-2 * k.m11, m22=k.m22, Gb=k.Gb)
    assert any("D2 = m11 + m12 cos" in p for p in nominal_model_problems(bad_d2))


@pytest.mark.parametrize("model", FMUS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_fmi2error_and_never_a_nan_output(fmus, model, value):
    """The refused input is fmi2Error: the error state, where the outputs still read (finite) and a state
    saved before is the way on (FMI 2.0, 4.2.4); the input kept its value, so the step from there is good."""
    md = read_model_description(str(fmus / f"{model}.fmu"))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    calls = [["init"], ["get", []], ["save"]]
    for name in inputs:
        calls += [["set", {name: value}], ["get", []], ["step", 0.0, 1e-3], ["restore"], ["step", 0.0, 1e-3]]
    result = probe(fmus / f"{model}.fmu", *calls)
    good = result[1]["values"]
    for i, name in enumerate(inputs):
        set_, get, refused, restore, step = result[3 + 5 * i : 8 + 5 * i]
        assert set_["status"] == ERROR, name
        assert len(set_["log"]) == 1 and f"input {name} = {value!r} refused" in set_["log"][0]
        assert all(isinstance(v, float) for v in get["values"]), (name, get["values"])
        assert refused["status"] == ERROR and "not allowed in state error" in refused["log"][0], refused
        assert restore["status"] == OK and step["status"] in (OK, WARNING), (restore, step)
    assert all(isinstance(v, float) for v in good)


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_communication_step_is_refused_and_the_fmu_keeps_working(fmus, h):
    """fmi2Error (the error state): no step until a state saved before is restored, then it steps on."""
    result = probe(
        fmus / "MwipPlant.fmu",
        ["init"],
        ["save"],
        ["step", 0.0, h],
        ["step", 0.0, 1e-3],
        ["restore"],
        ["step", 0.0, 1e-3],
        ["get", ["theta_b"]],
    )
    assert result[2]["status"] == ERROR and "communication step must be finite and > 0" in result[2]["log"][0]
    assert result[3]["status"] == ERROR and "not allowed in state error" in result[3]["log"][0]
    assert result[4]["status"] == OK and result[5]["status"] == OK
    assert isinstance(result[6]["values"][0], float)


def test_step_beyond_the_stable_maximum_warns_once(fmus):
    result = probe(
        fmus / "TsmcNdoController.fmu", ["init"], ["step", 0.0, 0.1], ["step", 0.1, 0.1], ["step", 0.2, 1e-3]
    )
    assert result[1]["status"] == WARNING and "exceeds 0.0769 s" in result[1]["log"][0]
    assert result[2]["status"] == OK and result[2]["log"] == []
    assert result[3]["status"] == OK


@pytest.mark.parametrize("blob", [b"not json", b"[1, 2]", json.dumps({"params": "oops"}).encode()])
def test_corrupt_state_bytes_give_fmi2error_with_traceback_and_the_host_survives(fmus, blob):
    """Slave bytes that are no state, in the runtime's header (a stepComplete state at t = 0): the slave
    refuses them at fmi2SetFMUstate, with its traceback; the way on is a state saved before."""
    header = struct.pack("<8sHHIdQ", b"MWIPstat", 1, 2, 0, 0.0, len(blob))  # fmi2_python.c's header
    result = probe(
        fmus / "MwipPlant.fmu",
        ["init"],
        ["save"],
        ["set_state_bytes", (header + blob).hex()],
        ["restore"],
        ["step", 0.0, 1e-3],
    )
    assert result[2]["status"] == ERROR
    assert "fmi2SetFMUstate failed" in result[2]["log"][0] and "Traceback" in result[2]["log"][0]
    assert result[3]["status"] == OK and result[4]["status"] == OK
    bare = probe(fmus / "MwipPlant.fmu", ["init"], ["set_state_bytes", blob.hex()])  # without the header
    assert bare[1]["status"] == ERROR and f"fmi2DeSerializeFMUstate: {len(blob)} bytes refused" in bare[1]["log"][0]


def test_fixed_parameter_after_initialization_is_refused(fmus):
    result = probe(fmus / "MwipPlant.fmu", ["init"], ["set", {"mb": 100.0}], ["get", ["mb"]])
    assert result[1]["status"] == ERROR and "cannot change after initialization" in result[1]["log"][0]
    assert result[2]["values"] == [310.6]


def test_reset_returns_to_the_start_and_keeps_reporting_errors(fmus):
    """fmi2Reset from the error state: instantiated, with the start values (read in Initialization Mode)."""
    result = probe(
        fmus / "MwipPlant.fmu",
        ["set", {"mb": -1.0}],
        ["init"],
        ["reset"],
        ["setup"],
        ["enter"],
        ["get", ["mb", "theta_b"]],
        ["exit"],
        ["step", 0.0, 1e-3],
        ["set", {"mb": 100.0}],
    )
    assert result[1]["status"] == ERROR
    assert result[2]["status"] == OK
    assert result[5]["values"] == [310.6, -10 * math.pi / 180]
    assert result[6]["status"] == OK and result[7]["status"] == OK
    # A fresh slave after the reset still reports through the channel.
    assert result[8]["status"] == ERROR and "cannot change after initialization" in result[8]["log"][0]
