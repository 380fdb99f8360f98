"""Both FMUs' model descriptions: validity, units, descriptions, dependencies, default experiment."""

from __future__ import annotations

import re
import zipfile
from xml.etree import ElementTree

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

pytestmark = pytest.mark.integration
FMUS = ("MwipPlant", "TsmcNdoController", "TsmcController", "LqrController")
CONTROLLERS = FMUS[1:]


@pytest.mark.parametrize("model", FMUS)
def test_fmpy_validate_finds_nothing(fmus, model):
    assert validate_fmu(str(fmus / f"{model}.fmu")) == []


@pytest.mark.parametrize("model", FMUS)
def test_every_variable_has_unit_and_cited_description(fmus, model):
    md = read_model_description(str(fmus / f"{model}.fmu"))
    declared = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        if v.type == "Real":
            assert v.unit in declared, f"{v.name}: unit {v.unit!r} not declared"
            assert f"[{v.unit}]" in v.description, f"{v.name}: the description repeats the unit"
        assert re.search(r"eqs?\.|Table|Section", v.description), f"{v.name}: description cites no equation or table"
    assert {v.unit for v in md.modelVariables if v.type == "Real"} == declared


@pytest.mark.parametrize("model", FMUS)
def test_default_experiment_and_capabilities(fmus, model):
    md = read_model_description(str(fmus / f"{model}.fmu"))
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 30.0, 1e-3)
    assert md.coSimulation.needsExecutionTool is False
    assert md.coSimulation.canHandleVariableCommunicationStepSize is True


def test_output_dependencies(fmus):
    """Plant outputs depend on no input at the same instant; the controller's on the measured velocities and angle."""
    plant = read_model_description(str(fmus / "MwipPlant.fmu"))
    assert {u.variable.name: u.dependencies for u in plant.outputs} == {
        name: [] for name in ("theta_w", "omega_w", "theta_b", "omega_b", "fallen")
    }
    expected = {
        "TsmcNdoController": ["omega_w", "theta_b", "omega_b"],
        "TsmcController": ["theta_b", "omega_b"],
        "LqrController": ["omega_w", "theta_b", "omega_b"],
    }
    for model, deps in expected.items():
        ctrl = read_model_description(str(fmus / f"{model}.fmu"))
        for unknown in ctrl.outputs:
            assert [d.name for d in unknown.dependencies] == deps, model


def test_interface_names(fmus):
    """The names other tools depend on (issue 2)."""
    plant = read_model_description(str(fmus / "MwipPlant.fmu"))
    by = {c: sorted(v.name for v in plant.modelVariables if v.causality == c) for c in ("input", "output", "parameter")}
    assert by["input"] == ["tau_ext", "u"]
    assert by["output"] == sorted(["theta_w", "omega_w", "theta_b", "omega_b", "fallen"])
    # Every output a Real, so that a master reading all of them with fmi2GetReal can; fallen keeps the value
    # reference it had as a Boolean (issue 15).
    outputs = {v.name: (v.type, v.valueReference) for v in plant.modelVariables if v.causality == "output"}
    assert outputs["fallen"] == ("Real", 23) and {t for t, _ in outputs.values()} == {"Real"}
    assert set(by["parameter"]) >= {
        "mw", "Iw", "r", "mb", "Ib", "l", "Db", "Dw", "g", "theta_w0", "omega_w0", "theta_b0", "omega_b0",
        "tau_ex_amplitude", "tau_ex_omega", "tau_ex_phase",
    }  # fmt: skip
    ctrl = read_model_description(str(fmus / "TsmcNdoController.fmu"))
    by = {c: sorted(v.name for v in ctrl.modelVariables if v.causality == c) for c in ("input", "output", "parameter")}
    assert by["input"] == sorted(["theta_w", "omega_w", "theta_b", "omega_b"])
    assert by["output"] == sorted(["u", "S", "tau_d1_hat", "tau_d2_hat", "v"])
    assert set(by["parameter"]) == {
        "mw", "Iw", "r", "mb", "Ib", "l", "g", "gamma", "c", "d1", "d2", "c1", "c2", "c3", "c4", "phi", "Tf",
    }  # fmt: skip
    start = {v.name: float(v.start) for v in ctrl.modelVariables if v.causality == "parameter"}
    assert (start["mb"], start["Ib"], start["l"]) == (210.6, 55.0, 0.267)


def _structure(path):
    with zipfile.ZipFile(path) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    for key in ("guid", "generationDateAndTime"):
        root.attrib.pop(key)
    return ElementTree.tostring(root)


def test_rebuild_gives_the_same_model_structure(fmus, tmp_path):
    from mwip_cosim.build import build_fmus, fmu_tag, source_tag

    build_fmus(tmp_path, quiet=True)
    for model in FMUS:
        assert _structure(tmp_path / f"{model}.fmu") == _structure(fmus / f"{model}.fmu")
        assert fmu_tag(tmp_path / f"{model}.fmu") == source_tag()


def test_fmu_bundles_the_core_under_a_hashed_name(fmus):
    """The bundled package is mwip_<model>_<hash>, never plain mwip nor shared, so it cannot collide in sys.modules."""
    from mwip_cosim.build import source_tag

    packages = set()
    for model in FMUS:
        with zipfile.ZipFile(fmus / f"{model}.fmu") as zf:
            names = zf.namelist()
        assert f"resources/mwip_{model.lower()}_{source_tag()}/core/model.py" in names
        assert not any(n.startswith("resources/mwip/") for n in names)
        packages |= {n.split("/")[1] for n in names if n.startswith("resources/mwip_")}
    assert len(packages) == len(FMUS)


@pytest.mark.parametrize("model", CONTROLLERS)
def test_controllers_are_drop_in(fmus, model):
    """Every controller FMU has exactly the inputs and outputs of TsmcNdoController.fmu, in the same order."""

    def io(name):
        md = read_model_description(str(fmus / f"{name}.fmu"))
        return [(v.name, v.causality, v.unit) for v in md.modelVariables if v.causality in ("input", "output")]

    assert io(model) == io("TsmcNdoController")


def test_baseline_parameters(fmus):
    tsmc = read_model_description(str(fmus / "TsmcController.fmu"))
    start = {v.name: float(v.start) for v in tsmc.modelVariables if v.causality == "parameter"}
    assert {k: start[k] for k in ("F_ratio", "Gamma", "D", "c", "phi", "Tf")} == {
        "F_ratio": 0.7, "Gamma": 3.0, "D": 0.3, "c": 3.0, "phi": 0.05, "Tf": 1.0,
    }  # fmt: skip
    assert "reconstruct" in tsmc.description.lower()
    lqr = read_model_description(str(fmus / "LqrController.fmu"))
    start = {v.name: float(v.start) for v in lqr.modelVariables if v.causality == "parameter"}
    assert (start["K1"], start["K2"], start["K3"]) == (-43.141, -962.2, -255.2)


@pytest.mark.parametrize("model", FMUS)
def test_fmutool_check_finds_nothing(fmus, model):
    """A second validator: fmu-manipulation-toolbox's conformity and semantic checks."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    exe = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    p = subprocess.run(
        [exe, "-input", str(fmus / f"{model}.fmu"), "-check"], capture_output=True, text=True, timeout=120
    )
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    assert "seems to be compliant with FMI-2.0" in out, out
    assert "No semantic error" in out, out
    assert "ERROR" not in out and "WARNING" not in out, out


@pytest.mark.parametrize("model", FMUS)
def test_start_values_are_exactly_what_the_fmu_holds(fmus, open_fmu, model):
    """A master that applies the XML start values must not move the FMU by a rounding."""
    md = read_model_description(str(fmus / f"{model}.fmu"))
    reals = [v for v in md.modelVariables if v.type == "Real" and v.start is not None]
    fmu = open_fmu(fmus / f"{model}.fmu")
    fmu.fmu.setupExperiment(startTime=0.0)
    fmu.fmu.enterInitializationMode()  # the first state in which FMI 2.0 lets a host read values (4.2.4)
    assert fmu.get(*(v.name for v in reals)) == [float(v.start) for v in reals]
