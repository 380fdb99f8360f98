"""The MWIP closed loop as data, and the paper's scenario (Section 4 of Ri et al. 2014)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from .master import Connection, CosimError, CosimResult, simulate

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
    return simulate(
        closed_loop_fmus(fmus_dir, controller),
        CLOSED_LOOP,
        stop_time=stop_time,
        step_size=step,
        parameters=parameters,
        algorithm=algorithm,
        progress=progress,
        output=output,
    )
