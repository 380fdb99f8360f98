"""The MWIP closed loop as data, and the paper's scenario (Section 4 of Ri et al. 2014)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from mwip_cosim.master import Connection, CosimError, CosimResult, simulate

#: Controller FMUs by the name ``--controller`` takes.
CONTROLLERS: dict[str, str] = {
    "tsmc-ndo": "TsmcNdoController.fmu",
    "tsmc": "TsmcController.fmu",
    "lqr": "LqrController.fmu",
}

PLANT_FMU = "MwipPlant.fmu"

#: The closed loop: the plant's four outputs into the controller, its torque back.
CLOSED_LOOP: tuple[Connection, ...] = (
    Connection("plant.theta_w", "controller.theta_w"),
    Connection("plant.omega_w", "controller.omega_w"),
    Connection("plant.theta_b", "controller.theta_b"),
    Connection("plant.omega_b", "controller.omega_b"),
    Connection("controller.u", "plant.u"),
)

#: Section 4 of the paper: 0-30 s, h = 1 ms.
PAPER_STOP_TIME = 30.0
PAPER_STEP = 1e-3


def closed_loop_fmus(fmus_dir: str | Path, controller: str = "tsmc-ndo") -> dict[str, Path]:
    """The two FMU files of the closed loop.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory holding the built FMUs.
    controller : str, optional
        A key of :data:`CONTROLLERS`.

    Returns
    -------
    dict of str to pathlib.Path
        ``{"plant": ..., "controller": ...}``.
    """
    if controller not in CONTROLLERS:
        raise CosimError(f"unknown controller {controller!r}; choose one of {', '.join(CONTROLLERS)}")
    fmus_dir = Path(fmus_dir)
    return {"plant": fmus_dir / PLANT_FMU, "controller": fmus_dir / CONTROLLERS[controller]}


def parameter_problems(fmus: Mapping[str, Path], parameters: Mapping[str, object] | None = None) -> list[str]:
    """What the FMUs would refuse at ``fmi2ExitInitializationMode``, found before any run.

    The start values of each FMU's parameters, overridden by ``parameters``,
    go through the FMU's own check (:data:`mwip.core.validation.PROBLEMS`).

    Parameters
    ----------
    fmus : mapping of str to pathlib.Path
        Instance name to FMU file.
    parameters : mapping, optional
        ``{"plant.mb": 300.0}``; names of other instances or variables are left to the master.

    Returns
    -------
    list of str
        One line per problem, prefixed with the instance name.
    """
    from fmpy import read_model_description

    from mwip.core.validation import PROBLEMS

    problems = []
    for name, path in fmus.items():
        if not Path(path).is_file():
            continue  # the master reports the missing file
        md = read_model_description(str(path))
        check = PROBLEMS.get(md.coSimulation.modelIdentifier)
        if check is None:
            continue
        values: dict[str, object] = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
        for ref, value in (parameters or {}).items():
            instance, _, var = ref.partition(".")
            if instance == name and var in values:
                values[var] = value
        problems += [f"{name}: {problem}" for problem in check(values)]
    return problems


def simulate_closed_loop(
    fmus_dir: str | Path,
    controller: str = "tsmc-ndo",
    stop_time: float = PAPER_STOP_TIME,
    step: float = PAPER_STEP,
    parameters: Mapping[str, float | int | bool | str] | None = None,
    algorithm: str = "gauss-seidel",
    progress: Callable[[float], None] | None = None,
    output: str | Path | None = None,
) -> CosimResult:
    """Co-simulate the plant FMU with a controller FMU over :data:`CLOSED_LOOP`.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    controller : str, optional
        A key of :data:`CONTROLLERS`.
    stop_time : float, optional
        End time [s].
    step : float, optional
        Communication step [s].
    parameters : mapping, optional
        ``{"plant.mb": 300.0, "controller.phi": 0.1}``.
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Exchange scheme.
    progress : callable, optional
        Receives the fraction done.
    output : str or pathlib.Path, optional
        CSV file, written atomically.

    Returns
    -------
    CosimResult
        The trajectory.
    """
    fmus = closed_loop_fmus(fmus_dir, controller)
    problems = parameter_problems(fmus, parameters)
    if problems:
        raise CosimError("invalid parameters: " + "; ".join(problems))
    return simulate(
        fmus,
        CLOSED_LOOP,
        stop_time=stop_time,
        step_size=step,
        parameters=parameters,
        algorithm=algorithm,
        progress=progress,
        output=output,
    )
