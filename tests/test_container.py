"""The closed loop as one FMU: ``mwip-cosim export-fmu``, fmu-manipulation-toolbox's container built from our SSP.

The container's binary is the toolbox's own C code: it loads our FMUs' binaries and drives them itself. Run in
fmpy (FMI 2.0 and 3.0) and in the plain C host (FMI 2.0: no Python in the process, no LD_PRELOAD), each to our
master's late error within 10 %, with ``--set`` values taking effect.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import zipfile

import numpy as np
import pytest
from tools import needs_tool
from variants import VARIANT

from mwip_cosim.build import c_host_env
from mwip_cosim.build import unpack_fmu as unpack
from mwip_cosim.interop.container import TOOLBOX_LICENSE
from mwip_cosim.master import CosimError
from mwip_cosim.scenario import simulate_closed_loop
from mwip_cosim.scenario.metrics import late_max_abs

pytestmark = pytest.mark.integration
_toolbox = needs_tool(
    "fmu_manipulation_toolbox", importlib.util.find_spec("fmu_manipulation_toolbox") is not None, "the [interop] extra"
)

#: What the container must expose (a subset: every output, unfed input and parameter is there).
EXPOSED = {
    "output": {"plant.theta_w", "plant.omega_w", "plant.theta_b", "plant.omega_b", "plant.fallen", "controller.u"},
    "input": {"plant.tau_ext"},
    "parameter": {"plant.mb", "plant.omega_b0", "controller.gamma", "controller.c"},
}


@pytest.fixture(scope="module")
def reference(fmus):
    """Our master's run of the variant."""
    result = simulate_closed_loop(fmus, parameters=VARIANT)
    assert result.completed
    return result


@pytest.fixture(scope="module")
def ours(reference):
    """Our master's late error on the variant (the reference)."""
    return late_max_abs(reference["time"], reference["plant.theta_b"])


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def container(request, fmus, tmp_path_factory):
    from mwip_cosim.interop.container import export_fmu

    out = tmp_path_factory.mktemp(f"container{request.param}") / "MwipClosedLoop.fmu"
    return request.param, export_fmu(fmus, out, parameters=VARIANT, fmi=request.param)


def test_the_container_passes_fmpy_validate_and_exposes_the_loop(container):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    fmi, path = container
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == f"{fmi}.0" and md.coSimulation.modelIdentifier == "MwipClosedLoop"
    variables = {v.name: v for v in md.modelVariables}
    for causality, names in EXPOSED.items():
        assert {n for n in names if variables[n].causality == causality} == names, causality
    assert not set(VARIANT) & set(variables)  # built in: the toolbox would write them over a host's values
    assert variables["plant.theta_b"].unit == "rad" and variables["controller.u"].unit == "N.m"
    assert variables["plant.theta_b"].initial in (None, "calculated") and variables["plant.theta_b"].start is None
    assert "MIT" in md.license and "BSD-2-Clause" in md.license and "MwipPlant.fmu" in md.description
    with zipfile.ZipFile(path) as zf:
        assert "Renault SAS" in zf.read(f"documentation/{TOOLBOX_LICENSE}").decode()


def test_the_container_balances_the_body_in_fmpy(container, reference, ours):
    from fmpy import simulate_fmu

    _, path = container
    signals = ["plant.theta_b", "plant.fallen", "controller.v"]
    r = simulate_fmu(str(path), stop_time=30.0, step_size=1e-3, output_interval=1e-3, output=signals)
    assert r["plant.theta_b"][0] == -0.1 and r["plant.fallen"].max() == 0.0
    # The controller's built-in values: v is a function of x(0) and Tf only, whatever the exchange.
    assert np.max(np.abs(r["controller.v"] - reference["controller.v"])) <= 1e-9
    late = late_max_abs(r["time"], r["plant.theta_b"])
    # The container's own exchange (plant first, each on the other's latest outputs): the precision, not our bits.
    assert np.isfinite(late) and abs(late / ours - 1) <= 0.10


@pytest.mark.parametrize(("name", "value"), [("plant.mb", 400.0), ("controller.c", 4.0)])
def test_a_parameter_the_host_sets_reaches_the_embedded_fmu_set_before_or_after_setup(container, name, value):
    """The container's parameters are the host's in both versions, whenever the host sets them."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    fmi, path = container
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(str(path))

    def run(moment: str | None) -> np.ndarray:
        kwargs = {"unzipDirectory": unzipped, "modelIdentifier": md.coSimulation.modelIdentifier}
        slave = FMU2Slave(guid=md.guid, **kwargs) if fmi == 2 else FMU3Slave(guid=md.instantiationToken, **kwargs)
        slave.instantiate()
        set_value = slave.setReal if fmi == 2 else slave.setFloat64
        get_value = slave.getReal if fmi == 2 else slave.getFloat64
        if moment == "before":
            set_value([vr[name]], [value])
        if fmi == 2:
            slave.setupExperiment(startTime=0.0)
            if moment == "after":
                set_value([vr[name]], [value])
            slave.enterInitializationMode()
        else:
            slave.enterInitializationMode(startTime=0.0)
        slave.exitInitializationMode()
        theta_b = []
        for k in range(500):
            slave.doStep(k * 1e-3, 1e-3)
            theta_b.append(get_value([vr["plant.theta_b"]])[0])
        slave.terminate()
        slave.freeInstance()
        return np.array(theta_b)

    default, before = run(None), run("before")
    assert not np.array_equal(before, default)
    if fmi == 2:
        assert np.array_equal(run("after"), before)


def test_the_container_runs_in_a_plain_c_host(container, c_host, fmus, tmp_path):
    """With a parameter the host sets (a heavier true body), against our master on the same values."""
    fmi, path = container
    if fmi != 2:
        pytest.skip("the C host is an FMI 2.0 host")
    result = simulate_closed_loop(fmus, parameters={**VARIANT, "plant.mb": 330.0})
    ours = late_max_abs(result["time"], result["plant.theta_b"])
    p = subprocess.run(
        [str(c_host), "run", str(unpack(path, tmp_path)), "30", "0.001", "plant.theta_b", "plant.mb=330"],
        capture_output=True,
        text=True,
        env=c_host_env(),
        timeout=300,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    found = re.search(r"late_max_abs=(\S+) end=(\S+) failed=(\d)", p.stdout)
    assert found and found[3] == "0", p.stdout[-3000:]
    assert abs(float(found[1]) / ours - 1) <= 0.10


@pytest.mark.parametrize(("controller", "step", "fmi"), [("tsmc", 1e-3, 3), ("lqr", 1e-3, 2), ("tsmc-ndo", 2e-3, 2)])
def test_every_controller_and_step_builds_a_valid_container(fmus, tmp_path, controller, step, fmi):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from mwip_cosim.interop.container import export_fmu

    path = export_fmu(fmus, tmp_path / "Loop.fmu", controller, step=step, fmi=fmi)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert float(md.defaultExperiment.stepSize) == step
    assert {"plant.theta_b", "controller.u", "plant.tau_ext"} <= {v.name for v in md.modelVariables}


def test_export_fmu_refuses_bad_requests(fmus, tmp_path):
    from mwip_cosim.interop.container import export_fmu

    with pytest.raises(CosimError, match="out of range"):
        export_fmu(fmus, tmp_path / "Loop.fmu", parameters={"plant.mb": -1.0})
    with pytest.raises(CosimError, match="IDENTIFIER.fmu"):
        export_fmu(fmus, tmp_path / "my-loop.fmu")
    with pytest.raises(CosimError, match="2 or 3"):
        export_fmu(fmus, tmp_path / "Loop.fmu", fmi=1)
    assert not list(tmp_path.glob("*.fmu"))
