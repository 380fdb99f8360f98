"""fmi2GetFMUstate / fmi2SetFMUstate / serialisation / fmi2Reset on every FMU: exact, with all hidden state.

The closed loop is driven by hand through fmpy's FMU2Slave (a Gauss-Seidel
loop). A state saved mid-run and restored must reproduce the rest of the
trajectory bit for bit, also after going through the serialised bytes, and
also when the restore happens in a fresh instance.
"""

from __future__ import annotations

import math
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
    """fmi2Reset after a step returns to the start values, and the FMU initialises again."""
    ctrl = open_fmu(fmus / "TsmcNdoController.fmu", "reset")
    initial = ctrl.get(*CONTROLLER_OUT)
    ctrl.start(theta_b=0.05, omega_b=0.2)
    ctrl.step(0.0, H)
    ctrl.fmu.reset()
    assert ctrl.get(*CONTROLLER_OUT) == initial
    assert ctrl.get(*STATE) == [0.0, 0.0, -10 * math.pi / 180, 0.0]
    ctrl.start(theta_b=0.05, omega_b=0.2)  # and it initialises again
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
