"""Shared fixtures: the FMUs are built once per session, into a temporary directory."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from mwip_cosim.build import unpack_fmu as unpack
from mwip_cosim.interop.peers import FmuSlave

settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True, database=None, print_blob=True)
settings.register_profile(
    "thorough", max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True
)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))

HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    """The ``slow`` tests first (stable otherwise): with ``-n auto`` a long test that starts last sets the wall time."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> Path:
    """Directory with every project FMU, built and validated once per session."""
    from mwip_cosim.build import build_fmus

    out = tmp_path_factory.mktemp("fmus")
    build_fmus(out, quiet=True)
    return out


@pytest.fixture(scope="session")
def verified_fmus(tmp_path_factory) -> Path:
    """``mwip-cosim build --verified`` once: the FMUs, their pages with the verdicts, and ``verification/``.

    The one ``ci``-profile verification of the suite: the tests that read it share the xdist group
    ``verified``, so that it runs once (``--dist loadgroup``). With ``MWIP_VERIFIED_FMUS`` set, the build
    goes there and stays: CI publishes that report, the one this suite checked, instead of computing
    another (``.ci/run``).
    """
    from mwip_cosim.cli import main

    kept = os.environ.get("MWIP_VERIFIED_FMUS")
    out = Path(kept) if kept else tmp_path_factory.mktemp("verified") / "fmus"
    assert main(["build", "--verified", "--out", str(out)]) == 0
    return out


def build_test_slave(out: Path, script: str, class_name: str, binaries: dict[str, Path] | None = None) -> Path:
    """Build a test slave of ``tests/slaves`` into ``out`` with the project's runtime (``binaries``: by
    platform, as :func:`mwip_cosim.build.build_python_fmu` takes them; linux64 only by default).

    The slaves are plain pythonfmu scripts. Their FMU carries them as a package of its own, as ours
    (an FMU imports only what it carries, under its own names, and the standard library): the slave,
    the plant outputs it imports and mwip's pythonfmu module, which the build points at the FMU's own
    pythonfmu; the slaves' imports of pythonfmu and of each other become imports from the package.
    """
    from mwip_cosim.build import PYTHONFMU_API, build_python_fmu, source_dir

    def relative(match: re.Match) -> str:
        module = "pythonfmu_api" if match.group(1).startswith("pythonfmu") else match.group(1)
        return f"from .{module} import"

    stem = Path(script).stem
    package = out / "src" / f"{stem}_fmu"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text(f'"""The test FMU {class_name}, built from tests/slaves/{script}."""\n')
    for name in (script, "mwip_test_plant_outputs.py"):  # the plant outputs: imported by the slaves
        text = (HERE / "slaves" / name).read_text()
        (package / name).write_text(re.sub(r"(?m)^from (pythonfmu(?:\.\w+)?|mwip_test_\w+) import", relative, text))
    shutil.copy(source_dir() / f"{PYTHONFMU_API.replace('.', '/')}.py", package / "pythonfmu_api.py")
    fmu = out / f"{class_name}.fmu"
    return build_python_fmu(
        package, stem, class_name, fmu, f"{stem}_entry", binaries, "pythonfmu_api", needsExecutionTool=False
    )


@pytest.fixture(scope="session")
def failing_plant_fmu(tmp_path_factory) -> Path:
    """A plant-shaped test FMU whose doStep fails at t = 0.5 s."""
    return build_test_slave(tmp_path_factory.mktemp("failing"), "mwip_test_failing_plant.py", "FailingPlant")


@pytest.fixture(scope="session")
def raising_fmu(tmp_path_factory) -> Path:
    """A test FMU whose do_step (and, on request, exit_initialization_mode) raises a Python exception."""
    return build_test_slave(tmp_path_factory.mktemp("raising"), "mwip_test_raising_slave.py", "RaisingSlave")


@pytest.fixture(scope="session")
def state_slave_fmu(tmp_path_factory) -> Path:
    """A test FMU whose doStep returns fmi2Discard or fmi2Fatal on request (input ``outcome`` = 2 or 4)."""
    return build_test_slave(tmp_path_factory.mktemp("states"), "mwip_test_state_slave.py", "StateSlave")


@pytest.fixture(scope="session")
def c_host(tmp_path_factory) -> Path:
    """``src/mwip_cosim/c_host/fmi_host.c`` compiled: a plain C FMI host (no Python in its process)."""
    from mwip_cosim.build import compile_c_host

    return compile_c_host(tmp_path_factory.mktemp("c_host") / "fmi_host")


@pytest.fixture(scope="session")
def unpacked(fmus, tmp_path_factory) -> dict[str, Path]:
    """Every project FMU unpacked once: model identifier to directory."""
    out = tmp_path_factory.mktemp("unpacked")
    return {fmu.stem: unpack(fmu, out) for fmu in sorted(fmus.glob("*.fmu"))}


class FmuHandle(FmuSlave):
    """A directly driven FMU instance (fmpy's FMU2Slave, :class:`~mwip_cosim.interop.peers.FmuSlave`) by name."""

    def start(self, start_time: float = 0.0, **values: float) -> None:
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        self.set(**values)
        self.fmu.exitInitializationMode()

    def set(self, **values: float) -> None:
        for name, value in values.items():
            self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)


@pytest.fixture
def open_fmu():
    """Factory of :class:`FmuHandle`; every handle is freed after the test."""
    handles = []

    def factory(path: Path, name: str = "instance") -> FmuHandle:
        handle = FmuHandle(path, name)
        handles.append(handle)
        return handle

    yield factory
    for handle in handles:
        handle.close()


@pytest.fixture(scope="session")
def paper_cosim(fmus):
    """The paper's scenario co-simulated through the FMUs at h = 1 ms, 0-30 s."""
    from mwip_cosim.scenario import simulate_closed_loop

    result = simulate_closed_loop(fmus, "tsmc-ndo", stop_time=30.0, step=1e-3)
    assert result.completed, result.message
    return result


@pytest.fixture(scope="session")
def paper_reference():
    """The continuous-time reference of the paper's scenario on the 1 ms grid."""
    from mwip_cosim.reference.continuous import simulate_reference

    return simulate_reference(np.linspace(0.0, 30.0, 30001))
