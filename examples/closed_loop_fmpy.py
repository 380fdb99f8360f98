"""The paper's closed loop from the two FMU files, with nothing but fmpy: a minimal Gauss-Seidel master.

It needs no part of this project: no ``mwip``, no ``mwip_cosim``, no
pythonfmu. Each FMU carries its own Python code and the project's FMI runtime;
in a Python host it runs in the host's interpreter (here, the one running
fmpy). CI runs it in a fresh venv that holds fmpy alone::

    python -m venv /tmp/fmpy-only && /tmp/fmpy-only/bin/pip install fmpy
    /tmp/fmpy-only/bin/python examples/closed_loop_fmpy.py --fmus build/fmus

At every communication point ``t_k``: the plant's outputs go to the
controller, its torque ``u`` goes to the plant, then both step over
``[t_k, t_k + h)``. The same exchange as ``mwip-cosim simulate``, so the
result is the same bit for bit.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

STATE = ("theta_w", "omega_w", "theta_b", "omega_b")
CONTROLLERS = {"tsmc-ndo": "TsmcNdoController", "tsmc": "TsmcController", "lqr": "LqrController"}


class Instance:
    """One FMU instance and its value references by name."""

    def __init__(self, path: Path, name: str) -> None:
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.dir = extract(str(path))
        self.fmu = FMU2Slave(
            guid=md.guid, unzipDirectory=self.dir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name
        )
        self.fmu.instantiate()

    def refs(self, *names: str) -> list[int]:
        return [self.vr[n] for n in names]

    def free(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def run(fmus: Path, controller: str, stop_time: float, step: float) -> list[list[float]]:
    """Rows ``[t, theta_w, omega_w, theta_b, omega_b, u]`` at every ``t_k = k h``."""
    plant = Instance(fmus / "MwipPlant.fmu", "plant")
    ctrl = Instance(fmus / f"{CONTROLLERS[controller]}.fmu", "controller")
    x_vr, xin_vr, u_vr, uin_vr = plant.refs(*STATE), ctrl.refs(*STATE), ctrl.refs("u"), plant.refs("u")
    rows = []
    try:
        for inst in (plant, ctrl):
            inst.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
            inst.fmu.enterInitializationMode()

        def exchange(t: float) -> None:
            x = plant.fmu.getReal(x_vr)
            ctrl.fmu.setReal(xin_vr, x)
            u = ctrl.fmu.getReal(u_vr)
            plant.fmu.setReal(uin_vr, u)
            rows.append([t, *x, *u])

        exchange(0.0)  # in Initialization Mode: the controller starts from the plant's initial state
        for inst in (plant, ctrl):
            inst.fmu.exitInitializationMode()
        rows.clear()
        exchange(0.0)
        n = round(stop_time / step)
        for k in range(n):
            t = k * step
            plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=step)
            ctrl.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=step)
            exchange((k + 1) * step)
    finally:
        plant.free()
        ctrl.free()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmus", type=Path, default=Path("build/fmus"), help="directory of the FMU files")
    parser.add_argument("--controller", choices=sorted(CONTROLLERS), default="tsmc-ndo")
    parser.add_argument("--stop-time", type=float, default=30.0, help="end time [s]")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    parser.add_argument("--output", type=Path, help="CSV file for the trajectory")
    args = parser.parse_args(argv)
    rows = run(args.fmus, args.controller, args.stop_time, args.step)
    if args.output is not None:
        with open(args.output, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["time", *(f"plant.{n}" for n in STATE), "controller.u"])
            writer.writerows(rows)
    late = max((abs(r[3]) for r in rows if r[0] >= 5.0), default=float("nan"))
    print(f"{args.controller}: {len(rows) - 1} steps of {args.step:g} s; max|theta_b| over t >= 5 s = {late:.6e} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
