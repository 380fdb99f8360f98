"""The project's runtime in a Python host (fmpy): exceptions, statuses and signals."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from signals import default_sigint
from tools import require_module

pytestmark = pytest.mark.integration


def test_a_python_exception_in_fmpy_is_fmi2error_with_its_traceback(raising_fmu, open_fmu, capsys):
    from fmpy.fmi1 import FMICallException

    fmu = open_fmu(raising_fmu)
    fmu.start()
    fmu.step(0.0, 1e-3)
    fmu.step(1e-3, 1e-3)
    status = fmu.fmu._functions["fmi2DoStep"](fmu.fmu.component, 2e-3, 1e-3, 1)
    assert status == 3  # fmi2Error, not fmi2Fatal: the instance is still usable
    with pytest.raises(FMICallException):
        fmu.step(3e-3, 1e-3)
    out = capsys.readouterr().out  # fmpy's default logger prints what the FMU logs
    assert "do_step raised a Python exception" in out and "ZeroDivisionError" in out, out
    assert "Traceback (most recent call last)" in out
    assert fmu.fmu._functions["fmi2Reset"](fmu.fmu.component) == 0
    fmu.start()
    fmu.step(0.0, 1e-3)  # after fmi2Reset the slave is new


SIGINT_HOST = textwrap.dedent(
    """
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = sys.argv[1]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="RaisingSlave", instanceName="s")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr["interrupt_in_step"]], [1.0])
    fmu.exitInitializationMode()
    where = "nowhere"
    try:
        status = fmu._functions["fmi2DoStep"](fmu.component, 0.0, 1e-3, 1)
        where = f"no KeyboardInterrupt, status {status}"
    except KeyboardInterrupt:
        where = "host"
    print("interrupt:", where, "theta_w:", fmu.getReal([vr["theta_w"]])[0], flush=True)
    fmu.terminate()
    fmu.freeInstance()
    """
)


def test_sigint_is_held_back_during_dostep_and_arrives_in_the_host(raising_fmu):
    """Ctrl-C during fmi2DoStep: the step completes, the KeyboardInterrupt is the host's, after the call."""
    p = subprocess.run(
        [sys.executable, "-c", SIGINT_HOST, str(raising_fmu)],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=default_sigint,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    # Unmasked, the KeyboardInterrupt would be raised inside do_step: fmi2Error, theta_w still 0.
    assert "interrupt: host theta_w: 1.0" in p.stdout, p.stdout + p.stderr
    assert "KeyboardInterrupt" not in p.stderr


def test_our_master_reads_a_percent_sign_as_it_was_logged(raising_fmu):
    from mwip_cosim.master import simulate

    result = simulate({"plant": raising_fmu}, [], stop_time=1e-3, step_size=1e-3)
    assert [r.message for r in result.log if r.status == 1] == [
        "initialized: 100% of 3 parameters (%d, %s are not formats here)"
    ]


def test_libcosim_worker_threads_run_the_fmus_as_its_calling_thread_does(fmus):
    """libcosim calls the FMUs from its own C++ worker threads: each gets a thread state once, results agree."""
    require_module("libcosimpy", why="the [interop] extra: libcosim's worker threads")
    import numpy as np

    from mwip_cosim.interop.libcosim import simulate_libcosim
    from mwip_cosim.scenario import CLOSED_LOOP, closed_loop_fmus

    runs = [
        simulate_libcosim(closed_loop_fmus(fmus), CLOSED_LOOP, 1.0, 1e-3, worker_threads=threads)
        for threads in (False, True)
    ]
    assert np.array_equal(runs[0]["plant.theta_b"], runs[1]["plant.theta_b"])
    assert abs(runs[1]["plant.theta_b"][-1]) < abs(runs[1]["plant.theta_b"][0])


LIBCOSIM_EXIT_HOST = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from mwip_cosim.interop.ssp import export_ssp

    log_output_level(CosimLogLevel.WARNING)  # libcosim's errors (an FMU's error status among them) still print
    ssp = export_ssp(Path(sys.argv[1]), Path(sys.argv[2]) / "loop.ssp", stop_time=1.0)
    execution = CosimExecution.from_ssp_file(str(ssp))
    assert execution.simulate_until(target_time=5_000_000)  # 5 steps of 1 ms
    print("ran to", execution.status().current_time, "ns", flush=True)
    # Nothing freed: libcosimpy destroys the execution, and with it the FMU instances
    # (fmi2Terminate, fmi2FreeInstance), after the interpreter has been finalized.
    """
)


def test_a_libcosimpy_script_that_frees_nothing_exits_quietly(fmus, tmp_path):
    """fmi2Terminate and fmi2FreeInstance after the interpreter's finalization: freed, no error line (issue item 6).

    Planted defect: the runtime's old fmi2Terminate, fmi2Error with "[error] fmi2Terminate: the Python
    interpreter has been finalized" from libcosim's logger, once per FMU.
    """
    require_module("libcosimpy", why="the [interop] extra: libcosim destroys its execution at interpreter exit")
    p = subprocess.run(
        [sys.executable, "-c", LIBCOSIM_EXIT_HOST, str(fmus), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    assert p.stdout.splitlines() == ["ran to 5000000 ns"], p.stdout + p.stderr
    assert p.stderr == "", p.stderr


def test_an_fmu_state_handle_is_overwritten_in_place_and_restores(fmus, open_fmu):
    """fmi2GetFMUstate with a non-NULL *FMUstate updates that state (FMI 2.0, 2.1.8); restore and free."""
    import ctypes

    fmu = open_fmu(fmus / "MwipPlant.fmu")
    fmu.start()
    f, c = fmu.fmu._functions, fmu.fmu.component
    state = ctypes.c_void_p()
    assert f["fmi2GetFMUstate"](c, ctypes.byref(state)) == 0 and state.value
    first = state.value
    for k in range(50):
        fmu.step(k * 1e-3, 1e-3)
    saved = fmu.get("theta_b", "omega_b")
    assert f["fmi2GetFMUstate"](c, ctypes.byref(state)) == 0 and state.value == first  # the same handle
    for k in range(50, 80):
        fmu.step(k * 1e-3, 1e-3)
    assert fmu.get("theta_b", "omega_b") != saved
    assert f["fmi2SetFMUstate"](c, state) == 0
    assert fmu.get("theta_b", "omega_b") == saved
    size = ctypes.c_size_t()
    assert f["fmi2SerializedFMUstateSize"](c, state, ctypes.byref(size)) == 0 and size.value > 0
    small = (ctypes.c_char * (size.value - 1))()
    assert f["fmi2SerializeFMUstate"](c, state, small, size.value - 1) == 3  # too small: fmi2Error (error state)
    assert f["fmi2FreeFMUstate"](c, ctypes.byref(state)) == 0 and not state.value
    assert f["fmi2SetFMUstate"](c, state) == 3  # a freed (NULL) state is refused


UNLOAD_HOST = textwrap.dedent(
    """
    import ctypes, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    for path in sys.argv[1:]:
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="x")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
        fmu.terminate()
        fmu.freeInstance()  # fmpy unloads the binary here
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    print("capsule:", get_name(sys._mwip_fmi2_sigint).decode(), flush=True)
    """
)


def test_what_the_runtime_leaves_in_the_interpreter_outlives_the_binary_that_left_it(fmus):
    """The SIGINT hold's capsule stays in ``sys`` after the FMU that made it is unloaded: nothing of it may
    point into that binary (its name did once: the next FMU's instantiate then read unmapped memory)."""
    p = subprocess.run(
        [sys.executable, "-c", UNLOAD_HOST, str(fmus / "MwipPlant.fmu"), str(fmus / "TsmcNdoController.fmu")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert "capsule: _mwip_fmi2_sigint" in p.stdout


def test_the_value_references_a_call_reaches_the_slave_with_are_its_own(fmus, open_fmu):
    """The runtime hands the slave the last call's references again only when they are the same ones.

    Calls of the same count with other references, in turn, read their own values; so do they after
    fmi2Reset (the references kept are released with the slave). Planted defect: a runtime that reused
    the references by count alone would read theta_w, omega_w for theta_b, omega_b here.
    """
    fmu = open_fmu(fmus / "MwipPlant.fmu")
    fmu.start(theta_w0=0.25, omega_w0=-0.5, theta_b0=-0.1, omega_b0=0.75)
    for _ in range(2):
        for _ in range(3):
            assert fmu.get("theta_w", "omega_w") == [0.25, -0.5]
            assert fmu.get("theta_b", "omega_b") == [-0.1, 0.75]
            assert fmu.get("omega_b", "theta_b") == [0.75, -0.1]
        assert fmu.fmu._functions["fmi2Reset"](fmu.fmu.component) == 0
        fmu.start(theta_w0=0.25, omega_w0=-0.5, theta_b0=-0.1, omega_b0=0.75)


PIN_HOST = textwrap.dedent(
    """
    import os, signal, sys, threading, time
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    path = sys.argv[1]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}

    def open_copy(delay):
        unzipped = extract(path)  # a copy of the binary of its own
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName="x")
        fmu.instantiate()
        fmu.setReal([vr["step_delay"]], [delay])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        binary = os.path.join(unzipped, "binaries", "linux64", md.coSimulation.modelIdentifier + ".so")
        return fmu, os.path.realpath(binary)

    def inside(thread, function):
        # The FMU's Python code runs in this interpreter, on the calling thread: its frame is that thread's.
        frame = sys._current_frames().get(thread.ident)
        while frame is not None and frame.f_code.co_name != function:
            frame = frame.f_back
        return frame is not None

    def mapped(library):
        with open("/proc/self/maps") as maps:
            return library in maps.read()

    a, library_a = open_copy(0.5)
    b, _ = open_copy(2.0)
    in_a = threading.Thread(target=a.doStep, args=(0.0, 1e-3))
    in_b = threading.Thread(target=b.doStep, args=(0.0, 1e-3))
    in_a.start()
    while not inside(in_a, "do_step"):  # A is in its doStep, so holds SIGINT (a sign, not a sleep)
        time.sleep(0.001)
    in_b.start()  # A's recorder is the action (A came first); B joins the hold
    in_a.join()  # A has left while B is still in
    a.terminate()
    a.freeInstance()  # fmpy unloads A's binary
    print("A mapped while B is in:", mapped(library_a), flush=True)
    interrupted = False
    try:
        os.kill(os.getpid(), signal.SIGINT)  # recorded by A's recorder: held back until B leaves
        print("held back:", in_b.is_alive(), flush=True)
        in_b.join()
        time.sleep(0.5)
    except KeyboardInterrupt:
        interrupted = True
    in_b.join()
    print("interrupted after B:", interrupted, flush=True)
    print("A mapped after B:", mapped(library_a), flush=True)
    """
)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps and the linux64 binary")
def test_a_binary_whose_recorder_is_the_action_stays_mapped_until_the_host_action_is_back(raising_fmu):
    """The SIGINT hold across two copies of the binary: A holds first, B joins, A leaves and is unloaded.

    A's recorder is still the process's SIGINT action while B is in: A's binary stays mapped (the
    pin it takes when it leaves before B), the SIGINT sent then is recorded and raised once B has left,
    and A's binary is unmapped after that. Without the pin the SIGINT would jump into unmapped code.
    """
    p = subprocess.run(
        [sys.executable, "-c", PIN_HOST, str(raising_fmu)],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=default_sigint,
    )
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    assert [line for line in p.stdout.splitlines() if not line.startswith("[")] == [  # not the FMUs' log
        "A mapped while B is in: True",
        "held back: True",
        "interrupted after B: True",
        "A mapped after B: False",
    ], p.stdout + p.stderr[-3000:]
