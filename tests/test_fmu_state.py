"""fmi2GetFMUstate / fmi2SetFMUstate / serialisation / fmi2Reset on every FMU: exact, with all hidden state.

The closed loop is driven by hand through fmpy's FMU2Slave (a Gauss-Seidel
loop). A state saved mid-run and restored must reproduce the rest of the
trajectory bit for bit, also after going through the serialised bytes, and
also when the restore happens in a fresh instance.
"""

from __future__ import annotations

import ctypes
import math
import struct
import subprocess
import sys

import pytest
from fmpy import read_model_description

pytestmark = pytest.mark.integration
STATE = ("theta_w", "omega_w", "theta_b", "omega_b")
CONTROLLER_OUT = ("u", "S", "tau_d1_hat", "tau_d2_hat", "v")
H = 1e-3


@pytest.mark.parametrize("model", ["MwipPlant", "TsmcNdoController", "TsmcController", "LqrController"])
def test_capability_flags_tell_the_truth(fmus, model):
    cs = read_model_description(str(fmus / f"{model}.fmu")).coSimulation
    assert cs.canGetAndSetFMUstate is True
    assert cs.canSerializeFMUstate is True
    assert cs.needsExecutionTool is False
    assert cs.canHandleVariableCommunicationStepSize is True


class Loop:
    """Plant and controller coupled Gauss-Seidel by hand, with a variable step sequence."""

    def __init__(self, open_fmu, fmus, controller: str, tag: str) -> None:
        self.plant = open_fmu(fmus / "MwipPlant.fmu", f"plant-{tag}")
        self.ctrl = open_fmu(fmus / f"{controller}.fmu", f"ctrl-{tag}")
        self.plant.start()
        self.ctrl.start(**dict(zip(STATE, self.plant.get(*STATE))))
        self.t = 0.0

    def exchange(self) -> list[float]:
        x = self.plant.get(*STATE)
        self.ctrl.set(**dict(zip(STATE, x)))
        y = self.ctrl.get(*CONTROLLER_OUT)
        self.plant.set(u=y[0])
        return x + y

    def run(self, steps: list[float]) -> list[list[float]]:
        rows = []
        for h in steps:
            rows.append([self.t, *self.exchange()])
            self.plant.step(self.t, h)
            self.ctrl.step(self.t, h)
            self.t += h
        rows.append([self.t, *self.exchange()])
        return rows

    def get_state(self):
        return self.t, self.plant.fmu.getFMUState(), self.ctrl.fmu.getFMUState()

    def set_state(self, saved) -> None:
        self.t, plant_state, ctrl_state = saved
        self.plant.fmu.setFMUState(plant_state)
        self.ctrl.fmu.setFMUState(ctrl_state)


def _steps(n: int) -> list[float]:
    # A variable step sequence: the FMUs declare canHandleVariableCommunicationStepSize.
    return [H * (1.0 + 0.5 * math.sin(0.37 * k)) for k in range(n)]


@pytest.mark.parametrize("controller", ["TsmcNdoController", "TsmcController", "LqrController"])
def test_restore_reproduces_the_trajectory_bit_for_bit(fmus, open_fmu, controller):
    loop = Loop(open_fmu, fmus, controller, "a")
    loop.run(_steps(300))  # through the cubic's start and the observer's transient
    saved = loop.get_state()
    first = loop.run(_steps(400))
    loop.set_state(saved)
    second = loop.run(_steps(400))
    assert first == second


def test_serialised_state_round_trips_into_a_fresh_instance(fmus, open_fmu):
    loop = Loop(open_fmu, fmus, "TsmcNdoController", "b")
    loop.run(_steps(250))
    t, plant_state, ctrl_state = loop.get_state()
    blobs = [fmu.serializeFMUstate(s) for fmu, s in ((loop.plant.fmu, plant_state), (loop.ctrl.fmu, ctrl_state))]
    first = loop.run(_steps(300))

    fresh = Loop(open_fmu, fmus, "TsmcNdoController", "c")
    fresh.set_state((t, fresh.plant.fmu.deSerializeFMUstate(blobs[0]), fresh.ctrl.fmu.deSerializeFMUstate(blobs[1])))
    assert fresh.run(_steps(300)) == first


def test_restore_after_a_fall_keeps_the_fall(fmus, open_fmu):
    """The fall flag and its time are hidden state too."""
    plant = open_fmu(fmus / "MwipPlant.fmu", "falling")
    plant.start(theta_b0=1.2)
    for k in range(2000):
        plant.step(k * H, H)
        if plant.fmu.getReal([plant.vr["fallen"]])[0]:
            break
    state = plant.fmu.getFMUState()
    before = plant.get(*STATE)
    plant.step(2.0, H)
    plant.fmu.setFMUState(state)
    assert plant.fmu.getReal([plant.vr["fallen"]]) == [1.0]
    assert plant.get(*STATE) == before
    assert abs(before[2]) == pytest.approx(math.pi / 2)


def test_reset_returns_to_the_start(fmus, open_fmu):
    """fmi2Reset after a step returns to the start values, and the FMU initialises again.

    The values are read in Initialization Mode: FMI 2.0 (4.2.4) allows no fmi2GetReal before it.
    """
    ctrl = open_fmu(fmus / "TsmcNdoController.fmu", "reset")

    def initial_values():
        ctrl.fmu.setupExperiment(startTime=0.0)
        ctrl.fmu.enterInitializationMode()
        return ctrl.get(*CONTROLLER_OUT), ctrl.get(*STATE)

    fresh = initial_values()
    ctrl.set(theta_b=0.05, omega_b=0.2)
    ctrl.fmu.exitInitializationMode()
    ctrl.step(0.0, H)
    ctrl.fmu.reset()
    assert initial_values() == fresh
    assert fresh[1] == [0.0, 0.0, -10 * math.pi / 180, 0.0]
    ctrl.set(theta_b=0.05, omega_b=0.2)  # and it initialises again
    ctrl.fmu.exitInitializationMode()
    ctrl.step(0.0, H)


REFUSE = """
import sys
from pathlib import Path
from mwip_cosim.master import Instance
log = []
fmus = Path(sys.argv[1])
plant = Instance("plant", fmus / "MwipPlant.fmu", log, True)
ctrl = Instance("controller", fmus / "TsmcNdoController.fmu", log, True)
for inst in (plant, ctrl):
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.fmu.exitInitializationMode()
vr = [v.valueReference for v in plant.md.modelVariables if v.name == "theta_b"]
before = plant.fmu.getReal(vr)
blob = ctrl.fmu.serializeFMUstate(ctrl.fmu.getFMUState())
status = plant.fmu._functions["fmi2SetFMUstate"](plant.component, plant.fmu.deSerializeFMUstate(blob))
assert status == 3, status  # fmi2Error
assert plant.fmu.getReal(vr) == before
print("\\n".join(f"{r.instance} {r.status} {r.message}" for r in log))
plant.free()
ctrl.free()
"""


def test_a_state_of_another_model_is_refused(fmus):
    """Restoring the controller's state into the plant changes nothing and logs why (own process: one logger)."""
    p = subprocess.run([sys.executable, "-c", REFUSE, str(fmus)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "plant 3 fmi2SetFMUstate failed" in p.stdout and "TsmcNdoController" in p.stdout


# -- the runtime's part of the state: the state machine, fmi2LastSuccessfulTime, fmi2Terminated ----------

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3  # fmi2StatusKind
HEADER = struct.Struct("<8sHHI d Q")  # the runtime's header of a serialised state (fmi2_python.c)


class Raw:
    """Raw FMI calls on an instance of :class:`conftest.FmuHandle`: statuses, not exceptions, and the log."""

    def __init__(self, handle, capfd) -> None:
        self.handle, self.f, self.c, self.capfd = handle, handle.fmu._functions, handle.fmu.component, capfd

    def __call__(self, name: str, *args) -> int:
        return self.f[name](self.c, *args)

    def messages(self) -> list[str]:
        """What the FMU logged since the last call of this method (fmpy's logger prints each message on a line)."""
        return [line for line in self.capfd.readouterr().out.splitlines() if line.strip()]

    def step(self, t: float, h: float) -> int:
        return self("fmi2DoStep", t, h, 1)

    def last_successful_time(self) -> tuple[int, float]:
        value = ctypes.c_double(-1.0)
        return self("fmi2GetRealStatus", LAST_SUCCESSFUL_TIME, ctypes.byref(value)), value.value

    def terminated(self) -> tuple[int, bool]:
        value = ctypes.c_int(-1)
        return self("fmi2GetBooleanStatus", TERMINATED, ctypes.byref(value)), bool(value.value)

    def get_state(self) -> ctypes.c_void_p:
        state = ctypes.c_void_p()
        assert self("fmi2GetFMUstate", ctypes.byref(state)) == OK and state.value
        return state

    def serialize(self, state) -> bytes:
        size = ctypes.c_size_t()
        assert self("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) == OK
        data = (ctypes.c_char * size.value)()
        assert self("fmi2SerializeFMUstate", state, data, size) == OK
        return bytes(data)

    def deserialize(self, data: bytes) -> tuple[int, ctypes.c_void_p]:
        state = ctypes.c_void_p()
        buffer = (ctypes.c_char * max(len(data), 1)).from_buffer_copy(data or b"\0")
        return self("fmi2DeSerializeFMUstate", buffer, len(data), ctypes.byref(state)), state


@pytest.fixture
def plant(fmus, open_fmu, capfd):
    """The plant, initialized (stepComplete, t = 0), driven through raw FMI calls."""
    handle = open_fmu(fmus / "MwipPlant.fmu", "plant")
    handle.start()
    raw = Raw(handle, capfd)
    raw.messages()
    return raw


def test_a_restored_state_gives_back_its_last_successful_time(plant):
    """Step to 1 ms, take the state, step on to 50 ms, restore it: fmi2LastSuccessfulTime says 1 ms again.

    Also from the serialised bytes, into the instance: the time travels in the runtime's header.
    """
    assert plant.step(0.0, 1e-3) == OK
    state = plant.get_state()
    data = plant.serialize(state)
    for k in range(1, 50):
        assert plant.step(k * 1e-3, 1e-3) == OK
    assert plant.last_successful_time() == (OK, pytest.approx(0.05, abs=1e-15))
    assert plant("fmi2SetFMUstate", state) == OK
    assert plant.last_successful_time() == (OK, 0.001)
    assert plant.step(1e-3, 1e-3) == OK and plant.last_successful_time() == (OK, 0.002)
    status, copy = plant.deserialize(data)
    assert status == OK and plant("fmi2SetFMUstate", copy) == OK
    assert plant.last_successful_time() == (OK, 0.001)
    for s in (state, copy):
        assert plant("fmi2FreeFMUstate", ctypes.byref(s)) == OK


@pytest.mark.parametrize("h", [-1.0, 0.0, math.nan, math.inf])
def test_a_refused_step_is_an_error_and_a_restored_state_steps_on_not_terminated(plant, h):
    """The issue's sequence: a refused step (h <= 0 or not finite), fmi2SetFMUstate, a good step: fmi2Terminated false.

    The refused step is fmi2Error with one message (the runtime refuses it before the slave) and
    the instance is in the error state (FMI 2.0, 4.2.4): stepping, terminating, the status calls
    and setting inputs are refused there, the outputs can still be read; fmi2SetFMUstate of a state
    taken in stepComplete is the way back, to stepComplete with the time it was taken at.
    """
    assert plant.step(0.0, 1e-3) == OK
    state = plant.get_state()
    before = plant.handle.get(*STATE)
    plant.messages()
    assert plant.step(1e-3, h) == ERROR
    (message,) = plant.messages()
    assert "communication step must be finite and > 0" in message
    for name, call in [
        ("fmi2DoStep", lambda: plant.step(1e-3, 1e-3)),
        ("fmi2Terminate", lambda: plant("fmi2Terminate")),
        ("fmi2GetBooleanStatus", lambda: plant.terminated()[0]),
        ("fmi2GetRealStatus", lambda: plant.last_successful_time()[0]),
        (
            "fmi2SetReal",
            lambda: plant("fmi2SetReal", (ctypes.c_uint * 1)(plant.handle.vr["u"]), 1, (ctypes.c_double * 1)(1.0)),
        ),
    ]:
        assert call() == ERROR, name
        (message,) = plant.messages()
        assert message.endswith("nothing was changed") and f"{name}: not allowed in state error" in message
    assert plant.handle.get(*STATE) == before  # fmi2GetReal: allowed, for debugging
    assert plant("fmi2SetFMUstate", state) == OK
    assert plant.terminated() == (OK, False)
    assert plant.last_successful_time() == (OK, 0.001)
    assert plant.step(1e-3, 1e-3) == OK
    assert plant.terminated() == (OK, False)
    assert plant.last_successful_time() == (OK, 0.002)
    assert plant("fmi2FreeFMUstate", ctypes.byref(state)) == OK


def test_a_step_whose_end_is_not_finite_is_refused_before_the_slave(plant):
    """t and h finite, t + h not (2**1023 + 2**1023 overflows): refused at the entry, the state unchanged."""
    assert plant.step(0.0, 1e-3) == OK
    before = plant.handle.get(*STATE)
    plant.messages()
    assert plant.step(2.0**1023, 2.0**1023) == ERROR
    (message,) = plant.messages()
    assert "refused: the communication step must be finite and > 0, the time finite" in message
    assert plant.handle.get(*STATE) == before


def test_reset_clears_the_time_and_the_flag_that_an_fmu_state_carries(plant):
    """After fmi2Reset: instantiated, fmi2LastSuccessfulTime 0, fmi2Terminated false.

    The status calls are not allowed in instantiated and fmi2SetupExperiment sets the time again, so
    they cannot tell; an FMU state taken right after the reset carries all three in its header.
    """
    for k in range(3):
        assert plant.step(k * 1e-3, 1e-3) == OK
    assert plant.last_successful_time() == (OK, pytest.approx(3e-3, abs=1e-15))
    assert plant("fmi2Reset") == OK
    state = plant.get_state()
    magic, _, index, flags, time, _ = HEADER.unpack_from(plant.serialize(state))
    assert (magic, index, flags, time) == (b"MWIPstat", 0, 0, 0.0)  # index 0: instantiated
    assert plant("fmi2FreeFMUstate", ctypes.byref(state)) == OK


def test_after_a_refused_step_reset_gives_a_fresh_instance(plant):
    """The other way on from the error state: fmi2Reset, to instantiated; initialize and step again."""
    assert plant.step(0.0, 1e-3) == OK and plant.step(1e-3, -1.0) == ERROR
    assert plant("fmi2Reset") == OK
    assert plant.step(0.0, 1e-3) == ERROR  # instantiated: not yet initialized
    plant.handle.start()
    assert plant.step(0.0, 1e-3) == OK
    assert plant.terminated() == (OK, False) and plant.last_successful_time() == (OK, 0.001)


def test_a_serialised_state_carries_the_state_machine_into_an_errored_instance(plant):
    """Bytes serialised in stepComplete, deserialised and restored into an instance in error: stepComplete."""
    assert plant.step(0.0, 1e-3) == OK
    data = plant.serialize(plant.get_state())
    assert plant.step(1e-3, math.nan) == ERROR
    status, copy = plant.deserialize(data)
    assert status == OK and plant("fmi2SetFMUstate", copy) == OK
    assert plant.step(1e-3, 1e-3) == OK and plant.last_successful_time() == (OK, 0.002)


def _corrupt(data: bytes) -> dict[str, bytes]:
    magic, version, index, flags, time, n = HEADER.unpack_from(data)
    body = data[HEADER.size :]
    return {
        "empty": b"",
        "short": data[: HEADER.size - 1],
        "truncated": data[:-1],
        "longer": data + b"x",
        "magic": b"XWIPstat" + data[8:],
        "version": HEADER.pack(magic, version + 1, index, flags, time, n) + body,
        "state": HEADER.pack(magic, version, 99, flags, time, n) + body,
        "fatal": HEADER.pack(magic, version, 8, flags, time, n) + body,  # no state is ever taken in fatal
        "flags": HEADER.pack(magic, version, index, 7, time, n) + body,
        "time": HEADER.pack(magic, version, index, flags, math.nan, n) + body,
        "length": HEADER.pack(magic, version, index, flags, time, n + 1) + body,
    }


def test_the_serialised_header_is_the_documented_one(plant):
    assert plant.step(0.0, 1e-3) == OK
    data = plant.serialize(plant.get_state())
    magic, version, index, flags, time, n = HEADER.unpack_from(data)
    assert (magic, version, index, flags, time, n) == (b"MWIPstat", 1, 2, 0, 0.001, len(data) - HEADER.size)
    assert data[HEADER.size :].startswith(b"{")  # the slave's own bytes (JSON) follow


@pytest.mark.parametrize("damage", list(_corrupt(b"MWIPstat" + bytes(24))))
def test_corrupted_serialised_bytes_are_refused_with_a_message(plant, damage):
    """Short, long or altered bytes: fmi2Error and one message saying why; the bytes never reach the slave."""
    assert plant.step(0.0, 1e-3) == OK
    state = plant.get_state()
    bad = _corrupt(plant.serialize(state))[damage]
    plant.messages()
    status, copy = plant.deserialize(bad)
    assert status == ERROR and copy.value is None
    (message,) = plant.messages()
    assert f"fmi2DeSerializeFMUstate: {len(bad)} bytes refused: " in message
    assert plant("fmi2SetFMUstate", state) == OK  # and the way back from the error state
    assert plant.step(1e-3, 1e-3) == OK


def test_a_discarded_step_says_terminated_until_a_state_before_it_is_restored(state_slave_fmu, open_fmu, capfd):
    """fmi2Discard: stepFailed, where the standard lets the master ask fmi2Terminated and fmi2LastSuccessfulTime.

    Then each way on that the standard allows from stepFailed: a state taken before (stepComplete,
    not terminated), a state taken in stepFailed (stepFailed again, terminated), fmi2Terminate, fmi2Reset.
    """
    handle = open_fmu(state_slave_fmu, "discarding")
    handle.start()
    raw = Raw(handle, capfd)
    assert raw.step(0.0, 1e-3) == OK
    before = raw.get_state()
    handle.set(outcome=2.0)
    assert raw.step(1e-3, 1e-3) == DISCARD
    assert raw.terminated() == (OK, True)
    assert raw.last_successful_time() == (OK, 0.001)  # the discarded step's start
    assert raw.step(1e-3, 1e-3) == ERROR  # stepFailed: no step
    failed = raw.get_state()
    assert raw("fmi2SetFMUstate", before) == OK  # stepComplete again
    assert raw.terminated() == (OK, False)
    handle.set(outcome=0.0)
    assert raw.step(1e-3, 1e-3) == OK and raw.last_successful_time() == (OK, 0.002)
    assert raw("fmi2SetFMUstate", failed) == OK  # stepFailed again, with its flag
    assert raw.terminated() == (OK, True) and raw.step(2e-3, 1e-3) == ERROR
    assert raw("fmi2Terminate") == OK  # allowed in stepFailed
    assert raw("fmi2Reset") == OK
    handle.start()
    assert raw.terminated() == (OK, False)  # cleared by the reset
    for s in (before, failed):
        assert raw("fmi2FreeFMUstate", ctypes.byref(s)) == OK


def test_a_state_of_another_instance_is_refused_and_its_bytes_are_taken(fmus, open_fmu, plant, capfd):
    """An FMU state belongs to its instance (it is freed with it): another instance refuses the handle with a
    message and stays where it was; the serialised bytes of the same state move."""
    other = open_fmu(fmus / "MwipPlant.fmu", "other")
    other.start()
    second = Raw(other, capfd)
    assert plant.step(0.0, 1e-3) == OK
    state = plant.get_state()
    second.messages()
    assert second("fmi2SetFMUstate", state) == ERROR
    (message,) = second.messages()
    assert "fmi2SetFMUstate: an FMU state of another instance (plant); serialise it to use it here" in message
    status, copy = second.deserialize(plant.serialize(state))
    # The refusal left the instance in error; fmi2DeSerializeFMUstate and fmi2SetFMUstate lead on from there.
    assert status == OK and second("fmi2SetFMUstate", copy) == OK
    assert second.last_successful_time() == (OK, 0.001) and second.step(1e-3, 1e-3) == OK
    assert second("fmi2FreeFMUstate", ctypes.byref(copy)) == OK
    assert plant("fmi2FreeFMUstate", ctypes.byref(state)) == OK


def test_a_start_time_that_is_not_finite_is_refused(fmus, open_fmu, capfd):
    handle = open_fmu(fmus / "MwipPlant.fmu", "plant")
    raw = Raw(handle, capfd)
    raw.messages()
    assert (
        raw("fmi2SetupExperiment", 0, ctypes.c_double(0.0), ctypes.c_double(math.nan), 0, ctypes.c_double(0.0)) == ERROR
    )
    (message,) = raw.messages()
    assert "fmi2SetupExperiment(startTime=nan) refused: the start time must be finite" in message
