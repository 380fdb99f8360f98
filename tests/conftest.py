"""Shared fixtures: the FMUs are built once per session, into a temporary directory."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True, database=None, print_blob=True)
settings.register_profile(
    "thorough", max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True
)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> Path:
    """Directory with every project FMU, built and validated once per session."""
    from mwip_cosim.build import build_fmus

    out = tmp_path_factory.mktemp("fmus")
    build_fmus(out, quiet=True)
    return out


@pytest.fixture(scope="session")
def failing_plant_fmu(tmp_path_factory) -> Path:
    """A plant-shaped test FMU whose doStep fails at t = 0.5 s."""
    from pythonfmu import FmuBuilder

    out = tmp_path_factory.mktemp("failing")
    src = out / "src"
    src.mkdir()
    shutil.copy(HERE / "slaves" / "mwip_test_failing_plant.py", src)
    return Path(FmuBuilder.build_FMU(src / "mwip_test_failing_plant.py", dest=out, needsExecutionTool=False))


class FmuHandle:
    """A directly driven FMU instance (fmpy's FMU2Slave) with variables by name."""

    def __init__(self, path: Path, name: str) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate()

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

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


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
    from mwip_cosim.reference import simulate_reference

    return simulate_reference(np.linspace(0.0, 30.0, 30001))


# pythonfmu 0.7's runtime now and then corrupts the heap while a process that loaded its FMUs shuts
# down (SIGABRT after every test has passed and been reported; see mwip_cosim.cli.console). The test
# process loads FMUs, so it ends the same way as the CLI: with the session's exit status, once pytest
# has reported everything, without the interpreter's teardown.
_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if _EXIT_STATUS and os.environ.get("MWIP_TEST_TEARDOWN") != "1":  # MWIP_TEST_TEARDOWN=1 keeps it
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
