"""The FMUs inside another tool's C binary: fmu-manipulation-toolbox's ``fmucontainer``.

``fmucontainer`` packs the plant and the TSMC-NDO controller into one FMU whose binary is the
toolbox's own C container: it loads our FMUs' binaries and drives them itself. Run in the plain C
host (no Python in the process, no LD_PRELOAD) and in fmpy.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from mwip_cosim.build import c_host_env
from mwip_cosim.build import unpack_fmu as unpack

pytestmark = pytest.mark.integration

LINKS = """rule;from_fmu;from_port;to_fmu;to_port
FMU;MwipPlant.fmu;;;
FMU;TsmcNdoController.fmu;;;
LINK;MwipPlant.fmu;theta_w;TsmcNdoController.fmu;theta_w
LINK;MwipPlant.fmu;omega_w;TsmcNdoController.fmu;omega_w
LINK;MwipPlant.fmu;theta_b;TsmcNdoController.fmu;theta_b
LINK;MwipPlant.fmu;omega_b;TsmcNdoController.fmu;omega_b
LINK;TsmcNdoController.fmu;u;MwipPlant.fmu;u
OUTPUT;MwipPlant.fmu;theta_b;;theta_b
"""


@pytest.fixture(scope="module")
def container(fmus, tmp_path_factory):
    tool = shutil.which("fmucontainer")
    if tool is None:
        pytest.skip("fmu-manipulation-toolbox (fmucontainer) is not installed")
    d = tmp_path_factory.mktemp("container")
    for name in ("MwipPlant.fmu", "TsmcNdoController.fmu"):
        shutil.copy(fmus / name, d)
    (d / "loop.csv").write_text(LINKS)
    p = subprocess.run(
        [tool, "-container", "loop.csv:0.001", "-sequential"], cwd=d, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0 and (d / "loop.fmu").is_file(), p.stdout + p.stderr
    return d / "loop.fmu"


def test_the_container_runs_our_fmus_in_a_c_host(container, c_host, tmp_path):
    p = subprocess.run(
        [str(c_host), "step", str(unpack(container, tmp_path)), "20"],
        capture_output=True,
        text=True,
        env=c_host_env(),
        timeout=120,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert p.stdout.count("fmi2DoStep returned 0") == 20 and "fmi2DoStep after reset returned 0" in p.stdout
    assert p.stdout.rstrip().endswith("freed")


def test_the_container_balances_the_body_in_fmpy(container, paper_cosim):
    from fmpy import simulate_fmu

    from mwip_cosim.scenario.metrics import late_max_abs

    r = simulate_fmu(str(container), stop_time=30.0, step_size=1e-3, output_interval=1e-3, output=["theta_b"])
    late = late_max_abs(r["time"], r["theta_b"])
    ours = late_max_abs(paper_cosim["time"], paper_cosim["plant.theta_b"])
    # Another master's exchange (the container's own sequence): the paper's precision, not our bits.
    assert np.isfinite(late) and late == pytest.approx(ours, rel=0.05)
