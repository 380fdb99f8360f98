"""The closed loop as one FMU: ``mwip-cosim export-fmu``, fmu-manipulation-toolbox's container built from our SSP.

The container's binary is the toolbox's own C code: it loads our FMUs' binaries and drives them itself. Run in
fmpy (FMI 2.0 and 3.0) and in the plain C host (FMI 2.0: no Python in the process, no LD_PRELOAD), each to our
master's late error within 10 %, with ``--set`` values taking effect.
"""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from mwip_cosim.build import c_host_env
from mwip_cosim.build import unpack_fmu as unpack
from mwip_cosim.master import CosimError
from mwip_cosim.scenario import simulate_closed_loop
from mwip_cosim.scenario.metrics import late_max_abs

pytestmark = pytest.mark.integration
pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox ([interop] extra) is not installed")

#: A variant whose values must reach both embedded FMUs.
VARIANT = {"plant.theta_b0": -0.1, "controller.phi": 0.1}
#: What the container must expose (a subset: every output, unfed input and parameter is there).
EXPOSED = {
    "output": {"plant.theta_w", "plant.omega_w", "plant.theta_b", "plant.omega_b", "plant.fallen", "controller.u"},
    "input": {"plant.tau_ext"},
    "parameter": {"plant.mb", "plant.theta_b0", "controller.phi", "controller.gamma"},
}


@pytest.fixture(scope="module")
def ours(fmus):
    """Our master's late error on the variant (the reference)."""
    result = simulate_closed_loop(fmus, parameters=VARIANT)
    return late_max_abs(result["time"], result["plant.theta_b"])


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
        if fmi == 3 and causality == "parameter":  # the --set values are fixed in an FMI 3.0 container
            assert not set(VARIANT) & set(variables)
            names = names - set(VARIANT)
        assert {n for n in names if variables.get(n) and variables[n].causality == causality} == names, causality
    if fmi == 2:
        assert float(variables["plant.theta_b0"].start) == -0.1 and float(variables["controller.phi"].start) == 0.1
    assert variables["plant.theta_b"].unit == "rad" and variables["controller.u"].unit == "N.m"
    assert variables["plant.theta_b"].initial in (None, "calculated") and variables["plant.theta_b"].start is None
    assert md.license == "MIT" and "MwipPlant.fmu" in md.description


def test_the_container_balances_the_body_in_fmpy(container, ours):
    from fmpy import simulate_fmu

    _, path = container
    r = simulate_fmu(
        str(path), stop_time=30.0, step_size=1e-3, output_interval=1e-3, output=["plant.theta_b", "plant.fallen"]
    )
    assert r["plant.theta_b"][0] == -0.1 and r["plant.fallen"].max() == 0.0
    late = late_max_abs(r["time"], r["plant.theta_b"])
    # The container's own exchange (plant first, each on the other's latest outputs): the precision, not our bits.
    assert np.isfinite(late) and abs(late / ours - 1) <= 0.10


@pytest.mark.parametrize("name", ["plant.mb", "plant.theta_b0"])
def test_the_containers_parameters_reach_the_embedded_fmus(container, name):
    """A parameter the host sets changes the run; in FMI 3.0 only those not fixed with --set are parameters."""
    from fmpy import simulate_fmu

    fmi, path = container
    if fmi == 3 and name in VARIANT:
        pytest.skip("fixed at build time in an FMI 3.0 container (the toolbox's start values win)")
    kwargs = {"stop_time": 2.0, "step_size": 1e-3, "output_interval": 1e-3, "output": ["plant.theta_b"]}
    value = {"plant.mb": 400.0, "plant.theta_b0": -0.05}[name]
    r = simulate_fmu(str(path), start_values={name: value}, **kwargs)
    d = simulate_fmu(str(path), **kwargs)
    assert not np.array_equal(r["plant.theta_b"], d["plant.theta_b"])
    if name == "plant.theta_b0":
        assert r["plant.theta_b"][0] == -0.05


def test_the_container_runs_in_a_plain_c_host(container, c_host, ours, tmp_path):
    fmi, path = container
    if fmi != 2:
        pytest.skip("the C host is an FMI 2.0 host")
    p = subprocess.run(
        [str(c_host), "run", str(unpack(path, tmp_path)), "30", "0.001", "plant.theta_b"],
        capture_output=True,
        text=True,
        env=c_host_env(),
        timeout=300,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    found = re.search(r"late_max_abs=(\S+) end=(\S+) failed=(\d)", p.stdout)
    assert found and found[3] == "0", p.stdout[-3000:]
    assert abs(float(found[1]) / ours - 1) <= 0.10


def test_export_fmu_refuses_bad_requests(fmus, tmp_path):
    from mwip_cosim.interop.container import export_fmu

    with pytest.raises(CosimError, match="out of range"):
        export_fmu(fmus, tmp_path / "Loop.fmu", parameters={"plant.mb": -1.0})
    with pytest.raises(CosimError, match="IDENTIFIER.fmu"):
        export_fmu(fmus, tmp_path / "my-loop.fmu")
    with pytest.raises(CosimError, match="2 or 3"):
        export_fmu(fmus, tmp_path / "Loop.fmu", fmi=1)
    assert not list(tmp_path.glob("*.fmu"))
