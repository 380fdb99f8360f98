"""The master never loses a result and never mixes two runs: determinism, independence, Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from signals import default_sigint

from mwip_cosim.master import Connection, simulate
from mwip_cosim.scenario import CLOSED_LOOP, simulate_closed_loop

pytestmark = pytest.mark.integration


def test_the_same_inputs_give_bit_identical_results(fmus):
    a = simulate_closed_loop(fmus, stop_time=2.0)
    b = simulate_closed_loop(fmus, stop_time=2.0)
    assert a.names == b.names and np.array_equal(a.data, b.data)


def test_two_instances_of_one_fmu_in_one_master_stay_independent(fmus):
    """Two closed loops, with different plants, in one master: each equals its own run alone."""
    pairs = {"a": -0.05, "b": 0.1}
    instances, connections = {}, []
    for tag in pairs:
        instances[f"plant_{tag}"] = fmus / "MwipPlant.fmu"
        instances[f"ctrl_{tag}"] = fmus / "TsmcNdoController.fmu"
        for c in CLOSED_LOOP:
            connections.append(
                Connection(
                    c.source.replace("plant.", f"plant_{tag}.").replace("controller.", f"ctrl_{tag}."),
                    c.target.replace("plant.", f"plant_{tag}.").replace("controller.", f"ctrl_{tag}."),
                )
            )
    both = simulate(
        instances,
        connections,
        stop_time=2.0,
        step_size=1e-3,
        parameters={f"plant_{t}.theta_b0": v for t, v in pairs.items()},
    )
    for tag, theta_b0 in pairs.items():
        alone = simulate_closed_loop(fmus, stop_time=2.0, parameters={"plant.theta_b0": theta_b0})
        assert np.array_equal(both[f"plant_{tag}.theta_b"], alone["plant.theta_b"]), tag
        assert np.array_equal(both[f"ctrl_{tag}.u"], alone["controller.u"]), tag


def test_two_masters_in_one_process_run_concurrently_and_keep_their_logs(fmus):
    """One master in a thread, one in the main thread, interleaved: same results as alone, own messages."""
    out = {}

    def run(key, **kw):
        out[key] = simulate_closed_loop(fmus, stop_time=2.0, **kw)

    thread = threading.Thread(target=run, args=("a",), kwargs={"parameters": {"plant.tau_ex_amplitude": 1e6}})
    thread.start()
    run("b")
    thread.join()
    alone = simulate_closed_loop(fmus, stop_time=2.0)
    assert np.array_equal(out["b"].data, alone.data)
    assert out["a"]["plant.fallen"][-1] and not out["b"]["plant.fallen"][-1]
    assert any("has fallen" in r.message for r in out["a"].log)
    assert not any("has fallen" in r.message for r in out["b"].log)


def wait_for_rows(process: subprocess.Popen, directory: Path, name: str, rows: int, timeout: float = 300.0) -> None:
    """Wait until the CSV helper has written more than ``rows`` rows of the run writing ``directory / name``.

    The sign that the run is stepping, whatever the machine's speed: the helper
    (:class:`mwip_cosim.csvstream.CsvStream`) writes the rows into its temporary file ``.NAME.*`` beside
    the destination as the run hands them over (a chunk of rows at a time), and a row is handed over
    only once its step is done. A progress line is no such sign: the first is printed before the FMUs
    are even loaded, the next one 30 s later in a log. ``timeout`` only guards against a hang.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert process.poll() is None, f"the run ended before writing {rows} rows: {process.communicate()}"
        written = sum(path.read_bytes().count(b"\n") - 1 for path in directory.glob(f".{name}.*"))
        if written > rows:
            return
        time.sleep(0.01)  # a poll, not a wait for the run: the condition above decides
    process.kill()
    pytest.fail(f"no {rows} rows written in {timeout} s: {process.communicate()}")


@pytest.mark.parametrize("group", [False, True], ids=["the-process", "its-group-as-a-terminal-does"])
def test_ctrl_c_stops_the_run_frees_the_fmus_and_keeps_a_complete_partial_result(fmus, tmp_path, group):
    """SIGINT mid-run: exit 130, every recorded row in the CSV, nothing left unpacked or half-written.

    Sent to the process, or to its process group as a terminal's Ctrl-C is, which includes the helper
    that writes the CSV (it leaves the decision to the run).
    """
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    out = tmp_path / "run.csv"
    env = {**os.environ, "TMPDIR": str(scratch)}
    args = [
        sys.executable,
        "-m",
        "mwip_cosim.cli",
        "simulate",
        "--fmus",
        str(fmus),
        "--stop-time",
        "30",
        "--output",
        str(out),
    ]
    p = subprocess.Popen(
        args,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
        start_new_session=group,
    )
    wait_for_rows(p, tmp_path, out.name, 100)  # stepping has begun: rows recorded and written
    if group:
        os.killpg(p.pid, signal.SIGINT)
    else:
        p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted at t =" in err and "partial result" in err
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert 100 < rows.shape[0] < 30001 and not np.isnan(rows).any()
    assert np.allclose(np.diff(rows[:, 0]), 1e-3)
    assert list(scratch.iterdir()) == [], "the FMUs' unpacked directories were not removed"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run.csv", "tmp"]  # no temp file of the CSV


FOREIGN_HOST = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="MwipPlant", instanceName="p")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
caught = []
try:
    for k in range(10**7):
        fmu.doStep(currentCommunicationPoint=k * 1e-4, communicationStepSize=1e-4)
        if k == 0:
            print("stepping", flush=True)  # the test's sign: a step is done, the loop runs (SIGINT is caught)
except BaseException as exc:  # fmpy raises on fmi2Error
    caught.append(f"{type(exc).__name__}: {exc}")
fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-4)  # still usable
fmu.terminate()
fmu.freeInstance()
print("caught", caught, flush=True)
"""


def test_ctrl_c_in_a_foreign_python_host_is_handed_back_not_fatal(fmus):
    """fmpy loop, SIGINT while the FMU's Python code runs: fmi2Error with the reason, never fmi2Fatal."""
    p = subprocess.Popen(
        [sys.executable, "-c", FOREIGN_HOST, str(fmus / "MwipPlant.fmu")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    assert p.stdout.readline().strip() == "stepping"  # inside the loop: no sleep, whatever the machine's speed
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    assert "Fatal" not in out + err and "fatal" not in out
    # SIGINT lands in the host's Python code or in the FMU's: a KeyboardInterrupt, or fmi2Error.
    assert "KeyboardInterrupt" in out or ("FMICallException" in out and "status 3" in out), out


def test_a_keyboard_interrupt_inside_the_fmu_code_fails_the_call_with_a_message(monkeypatch):
    """The adapter in-process: KeyboardInterrupt in the model's step is fmi2Error (False), logged, not raised."""
    from pythonfmu.enums import Fmi2Status

    from mwip.fmi.plant import MwipPlant

    slave = MwipPlant(instance_name="p", resources=None)
    slave.exit_initialization_mode()

    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(slave.core, "step", interrupted)
    assert slave.do_step(0.0, 1e-3) is False
    assert [(m.status, m.msg) for m in slave.log_queue][-1] == (
        Fmi2Status.error,
        "doStep interrupted (SIGINT): the call was not completed",
    )


def test_inputs_whose_sources_are_not_side_by_side_are_gathered(fmus):
    """A wiring whose sources are not adjacent in the result row (theta_w, theta_b, omega_b into the
    controller's omega_w, theta_b, omega_b) against a hand-written fmpy loop with the same wiring."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    wiring = {"theta_w": "omega_w", "theta_b": "theta_b", "omega_b": "omega_b"}  # plant output -> controller input
    connections = [Connection(f"plant.{s}", f"controller.{d}") for s, d in wiring.items()]
    connections.append(Connection("controller.u", "plant.u"))
    ours = simulate(
        {"plant": fmus / "MwipPlant.fmu", "controller": fmus / "TsmcNdoController.fmu"},
        connections,
        stop_time=0.5,
        step_size=1e-3,
    )

    def open_(name, path):
        md = read_model_description(str(path))
        fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=f"hand-{name}",
        )
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        return fmu, {v.name: v.valueReference for v in md.modelVariables}

    plant, pv = open_("plant", fmus / "MwipPlant.fmu")
    ctrl, cv = open_("controller", fmus / "TsmcNdoController.fmu")

    def exchange():
        x = plant.getReal([pv[s] for s in wiring])
        ctrl.setReal([cv[d] for d in wiring.values()], x)
        u = ctrl.getReal([cv["u"]])
        plant.setReal([pv["u"]], u)
        return plant.getReal([pv["theta_b"]])[0], u[0]

    exchange()
    plant.exitInitializationMode()
    ctrl.exitInitializationMode()
    rows = [exchange()]
    for k in range(500):
        plant.doStep(k * 1e-3, 1e-3)
        ctrl.doStep(k * 1e-3, 1e-3)
        rows.append(exchange())
    for fmu in (plant, ctrl):
        fmu.terminate()
        fmu.freeInstance()
    assert np.array_equal(ours["plant.theta_b"], [r[0] for r in rows])
    assert np.array_equal(ours["controller.u"], [r[1] for r in rows])


def test_the_master_knows_our_runtime_by_the_file_that_names_the_fmus_guid(fmus, tmp_path):
    """GIL-held calls only for FMUs on this project's runtime: ``resources/runtime.txt`` with the FMU's own GUID."""
    from fmpy import read_model_description

    from mwip_cosim.build import unpack_fmu
    from mwip_cosim.build.fmus import RUNTIME_FILE as WRITTEN
    from mwip_cosim.master.instance import RUNTIME_FILE, on_project_runtime

    assert RUNTIME_FILE == WRITTEN  # the name the build writes is the one the master reads
    unpacked = unpack_fmu(fmus / "MwipPlant.fmu", tmp_path)
    guid = read_model_description(str(fmus / "MwipPlant.fmu")).guid
    assert on_project_runtime(unpacked, guid)
    assert not on_project_runtime(unpacked, "{another FMU's GUID}")
    (unpacked / "resources" / RUNTIME_FILE).write_text("a file of the same name, of another tool\n")
    assert not on_project_runtime(unpacked, guid)
    (unpacked / "resources" / RUNTIME_FILE).unlink()
    assert not on_project_runtime(unpacked, guid)
