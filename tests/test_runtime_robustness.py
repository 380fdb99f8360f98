"""The FMUs survive what crashed pythonfmu 0.7's own runtime: many instances, invalid parameters, GC.

Run in a subprocess, so that a crash fails this test instead of killing the suite.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.integration

SCRIPT = textwrap.dedent(
    """
    import ctypes, gc, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    logs = []
    fmus = sys.argv[1]
    for model in ("MwipPlant", "TsmcNdoController"):
        path = f"{fmus}/{model}.fmu"
        md = read_model_description(path)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        for i in range(30):
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=model, instanceName=f"i{i}")
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            if i % 3 == 1:
                fmu.setReal([vr["mb"]], [-1.0])  # invalid: fmi2Error with a message, then doStep is refused
            status = fmu._functions["fmi2ExitInitializationMode"](fmu.component)
            assert status == (3 if i % 3 == 1 else 0), (model, i, status)
            status = fmu._functions["fmi2DoStep"](fmu.component, 0.0, 1e-3, 1)
            assert status == (3 if i % 3 == 1 else 0), (model, i, status)
            fmu._functions["fmi2GetReal"](fmu.component, (ctypes.c_uint * 3)(*list(vr.values())[:3]), 3,
                                          (ctypes.c_double * 3)())
            if i % 3 == 1:
                fmu.reset()  # the error state: fmi2Terminate is not allowed there (FMI 2.0, 4.2.4)
            else:
                fmu.terminate()
            fmu.freeInstance()
            gc.collect()
    print("survived", flush=True)
    """
)


def test_many_instances_and_invalid_parameters_do_not_crash(fmus):
    p = subprocess.run([sys.executable, "-c", SCRIPT, str(fmus)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "survived" in p.stdout
