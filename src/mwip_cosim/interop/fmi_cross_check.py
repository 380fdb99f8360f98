"""FMI cross-check artefacts for every FMU, in the layout of the FMI cross-check repository.

:func:`write_cross_check` writes, for each FMU ``X``,
``OUT/fmus/2.0/cs/<platform>/mwip-cosim/<version>/X/`` with

- ``X.fmu``;
- ``X_in.csv``: the input signals, taken from the paper's closed loop (the
  plant gets the controller's torque, the controllers get the plant's
  state), held over each communication step: a step is written as two rows
  at the same time, the value before and the value after;
- ``X_ref.csv``: the reference outputs, computed by :mod:`mwip.core` with
  the call sequence of an FMI importer that applies the inputs at ``t_k``,
  steps, and records at ``t_k+1`` (fmpy's ``simulate_fmu``);
- ``X_ref.opt``: ``StartTime``, ``StopTime``, ``StepSize``, ``RelTol`` (the
  rules' name for the options file);
- ``X_cc.sh``: the command that reproduces the result with fmpy, and
  ``ReadMe.md``.

An importer that applies the held inputs at the communication points and
steps at ``StepSize`` reproduces the reference exactly (fmpy does, bit for
bit). The run is 5 s at 1 ms, which keeps every file under the repository's
1 MB limit.
"""

from __future__ import annotations

import platform
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mwip_cosim import __version__
from mwip_cosim.files import atomic_write
from mwip_cosim.scenario import CONTROLLER_OUTPUTS, CONTROLLERS, PAPER_STEP, PLANT_FMU, STATES

#: Settings of the cross-check run.
START_TIME, STOP_TIME, STEP_SIZE, REL_TOL = 0.0, 5.0, PAPER_STEP, 1e-4

PLANT_OUTPUTS = STATES
CONTROLLER_INPUTS = STATES


def fmi_platform() -> str:
    """The cross-check platform name of this machine (``linux64``, ``win64``, ``darwin64``).

    Returns
    -------
    str
        The name.
    """
    system = {"Linux": "linux", "Windows": "win", "Darwin": "darwin"}.get(platform.system(), platform.system().lower())
    return f"{system}64"


def _closed_loop_signals(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's closed loop in-process: times, plant states and torques at ``t_0 ... t_n``."""
    from mwip_cosim.reference.inprocess import COLUMNS, simulate_inprocess

    run = simulate_inprocess(STEP_SIZE, START_TIME + n * STEP_SIZE, start_time=START_TIME)
    states = run[:, [COLUMNS.index(f"plant.{name}") for name in PLANT_OUTPUTS]]
    return run[:, 0], states, run[:, COLUMNS.index("controller.u")]


def _core(model: str):
    """The FMU's core object with its default parameters, built by the FMU's own adapter (outside FMI)."""
    import importlib

    from mwip_cosim.build import FMUS

    spec = next(s for s in FMUS if s.model == model)
    slave = getattr(importlib.import_module(f"mwip.{spec.module}"), model)(instance_name=model, resources=None)
    slave.setup_experiment(START_TIME, None, None)
    return slave.build_core()


def reference_signals(model: str, n: int) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Inputs and reference outputs of one FMU over ``n`` steps, from the core object its adapter builds.

    Parameters
    ----------
    model : str
        ``MwipPlant`` or a controller's model name.
    n : int
        Number of communication steps.

    Returns
    -------
    tuple
        ``(time, inputs, outputs)``: the ``n + 1`` communication points and
        one array per variable name.
    """
    t, states, torques = _closed_loop_signals(n)
    # Steps between the communication points t_k = t0 + k h, as an importer computes them:
    # t_k+1 - t_k differs from h by rounding at some k.
    h = np.diff(t)
    core = _core(model)
    if model == "MwipPlant":
        plant = core
        out = [plant.state]
        for k in range(n):
            plant.step(t[k], float(h[k]), float(torques[k]), 0.0)
            out.append(plant.state)
        inputs = {"u": torques, "tau_ext": np.zeros(n + 1)}
        return t, inputs, dict(zip(PLANT_OUTPUTS, np.array(out).T))
    # An importer sets the inputs of t_k, steps, and records at t_k+1 (inputs still those of t_k).
    for i, x in enumerate(states[0]):
        core.set_input(i, float(x))
    core.start()
    out = [core.outputs()]
    for k in range(n):
        for i, x in enumerate(states[k]):
            core.set_input(i, float(x))
        core.step(t[k], float(h[k]))
        out.append(core.outputs())
    return t, dict(zip(CONTROLLER_INPUTS, states.T)), dict(zip(CONTROLLER_OUTPUTS, np.array(out).T))


def _write_csv(path: Path, t: np.ndarray, columns: dict[str, np.ndarray], hold: bool = False) -> None:
    """Write a cross-check CSV; ``hold`` writes sample-and-hold signals as steps.

    A step is two rows at ``t_k``: the value before, then the value after (the
    rules' encoding of a discontinuity). An importer then applies exactly the
    held sample; with one row per sample, fmpy interpolates linearly between
    rows and is off by rounding even at the samples.
    """

    def row(k: int, j: int) -> str:
        # repr: the shortest text that reads back as the same double.
        return ",".join([repr(float(t[k])), *(repr(float(v[j])) for v in columns.values())]) + "\n"

    def write(f) -> None:
        f.write(",".join(['"time"', *(f'"{name}"' for name in columns)]) + "\n")
        for k in range(len(t)):
            if hold and k > 0:
                f.write(row(k, k - 1))
            f.write(row(k, k))

    atomic_write(path, write)


def write_cross_check(fmus_dir: str | Path, out: str | Path, models: Sequence[str] | None = None) -> list[Path]:
    """Write the cross-check directory of every FMU.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    out : str or pathlib.Path
        Root of the cross-check tree (``fmus/2.0/cs/...`` is created in it).
    models : sequence of str, optional
        Model names; default every FMU of the project.

    Returns
    -------
    list of pathlib.Path
        The model directories written.
    """
    fmus_dir = Path(fmus_dir)
    models = list(models or [Path(PLANT_FMU).stem, *(Path(f).stem for f in CONTROLLERS.values())])
    n = round((STOP_TIME - START_TIME) / STEP_SIZE)
    root = Path(out) / "fmus" / "2.0" / "cs" / fmi_platform() / "mwip-cosim" / __version__
    written = []
    for model in models:
        fmu = fmus_dir / f"{model}.fmu"
        if not fmu.is_file():
            raise FileNotFoundError(f"{fmu} not found; build the FMUs first: mwip-cosim build --out {fmus_dir}")
        d = root / model
        d.mkdir(parents=True, exist_ok=True)
        atomic_write(d / fmu.name, lambda f, fmu=fmu: f.write(fmu.read_bytes()), binary=True)
        t, inputs, outputs = reference_signals(model, n)
        _write_csv(d / f"{model}_in.csv", t, inputs, hold=True)
        _write_csv(d / f"{model}_ref.csv", t, outputs)
        atomic_write(
            d / f"{model}_ref.opt",
            lambda f: f.write(
                f"StartTime,{START_TIME!r}\nStopTime,{STOP_TIME!r}\nStepSize,{STEP_SIZE!r}\nRelTol,{REL_TOL!r}\n"
            ),
        )
        atomic_write(
            d / f"{model}_cc.sh",
            lambda f, m=model: f.write(
                "#!/bin/sh\n# Reproduce the reference with fmpy; compare X_out.csv with X_ref.csv.\n"
                f"fmpy simulate {m}.fmu --input-file {m}_in.csv --start-time {START_TIME!r} "
                f"--stop-time {STOP_TIME!r} --output-interval {STEP_SIZE!r} --output-file {m}_out.csv\n"
            ),
        )
        (d / f"{model}_cc.sh").chmod(0o755)
        atomic_write(
            d / "ReadMe.md",
            lambda f, m=model, names=list(outputs): f.write(
                f"# {m}\n\nExported by mwip-cosim {__version__} (a Python FMU: in a host without "
                "Python its runtime loads a CPython shared library, see the project README).\n\n"
                f"Inputs `{m}_in.csv` come from the paper's closed loop (Ri et al. 2014, Section 4), one row per "
                f"communication point, held over each step of {STEP_SIZE:g} s. The reference `{m}_ref.csv` "
                f"({', '.join(names)}) is computed by the project's core with the call sequence: set the inputs "
                "of t_k, step to t_k+1, record. `sh "
                f"{m}_cc.sh` reproduces it with fmpy.\n"
            ),
        )
        written.append(d)
    return written
