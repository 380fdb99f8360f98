"""The MWIP closed loop as data, and the paper's scenario (Section 4 of Ri et al. 2014).

The one place for the names of the loop's signals, its connections, the paper's scenario (30 s at
1 ms, theta_b(0) and tau_ex of eq. (31)) and the parameters of Table 2. The numbers of the scenario
and of Table 2 are those the FMUs carry as start values (:mod:`mwip.core.params`, which the FMUs
bundle and so cannot import from here); this module names them for everything outside the FMUs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from mwip.core.params import (
    NOMINAL,
    PAPER_DISTURBANCE,
    PAPER_INITIAL_STATE,
    PAPER_STEP,
    PAPER_STOP_TIME,
    STATE,
    TRUE,
    MwipParams,
)
from mwip_cosim.master import Connection, CosimError, CosimResult, simulate

#: The plant's state ``x = (theta_w, omega_w, theta_b, omega_b)`` of eq. (4), in this order: the
#: plant's outputs and every controller's inputs.
STATES: tuple[str, ...] = STATE

#: The plant's inputs: the control torque ``u`` and an external torque added to ``tau_ex`` of eq. (31).
PLANT_INPUTS: tuple[str, ...] = ("u", "tau_ext")

#: The plant's fall indicator (an output: a fall is a result, not an error).
FALL_OUTPUT = "fallen"

#: Every controller's outputs, the same for the TSMC-NDO and the baselines (which give 0 where they have
#: no such signal): the torque, the sliding variable, the disturbance estimates and the augmenting term.
CONTROLLER_OUTPUTS: tuple[str, ...] = ("u", "S", "tau_d1_hat", "tau_d2_hat", "v")

#: Controller FMUs by the name ``--controller`` takes.
CONTROLLERS: dict[str, str] = {
    "tsmc-ndo": "TsmcNdoController.fmu",
    "tsmc": "TsmcController.fmu",
    "lqr": "LqrController.fmu",
}

PLANT_FMU = "MwipPlant.fmu"

#: The closed loop: the plant's four outputs into the controller, its torque back.
CLOSED_LOOP: tuple[Connection, ...] = (
    *(Connection(f"plant.{name}", f"controller.{name}") for name in STATES),
    Connection("controller.u", "plant.u"),
)

#: Start values of inputs bound to parameters: each controller input starts at the plant's initial
#: state (``plant.theta_w0`` ... ``plant.omega_b0``), so that a master that passes nothing in
#: Initialization Mode still starts the loop from x(0). Used where the loop is written out (SSP).
INPUT_STARTS: tuple[Connection, ...] = tuple(Connection(f"plant.{name}0", f"controller.{name}") for name in STATES)

#: The system's name and description where the loop is written out (SSP).
SYSTEM_NAME = "mwip_closed_loop"
SYSTEM_DESCRIPTION = (
    "Ri et al. 2014, Section 4: the MWIP plant under a balance controller, "
    "sample-and-hold coupling at the communication step"
)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop scenario: horizon, step, initial state, disturbance, true and nominal parameters.

    Attributes
    ----------
    stop_time : float
        End time [s] (the start is 0).
    step : float
        Communication step [s].
    initial_state : tuple of float
        ``x(0) = (theta_w, omega_w, theta_b, omega_b)`` [rad, rad/s, rad, rad/s].
    disturbance : tuple of float
        ``(amplitude [N.m], omega [rad/s], phase [rad])`` of eq. (31).
    plant : MwipParams
        The true plant (Table 2, "true" column).
    nominal : MwipParams
        The controller's model (Table 2, "nominal" column).
    """

    stop_time: float
    step: float
    initial_state: tuple[float, float, float, float]
    disturbance: tuple[float, float, float]
    plant: MwipParams
    nominal: MwipParams

    @property
    def theta_b0_deg(self) -> float:
        """``theta_b(0)`` in degrees (rounded to 12 digits: -10.0 for the paper, not -9.999999999999998)."""
        return round(math.degrees(self.initial_state[2]), 12)

    def disturbance_text(self, unicode: bool = False) -> str:
        """``tau_ex`` of eq. (31) as text: ``"100 sin(2 t + pi/2) N.m"`` (``unicode``: ``"100 sin(2t + π/2) N·m"``).

        Parameters
        ----------
        unicode : bool, optional
            Typeset for reports (π, N·m) rather than for plain data files.

        Returns
        -------
        str
            The disturbance, with its phase as a fraction of pi where it is one.
        """
        amplitude, omega, phase = self.disturbance
        ratio = Fraction(phase / math.pi).limit_denominator(12)
        pi = "π" if unicode else "pi"
        if math.isclose(float(ratio) * math.pi, phase, rel_tol=1e-12, abs_tol=1e-15):
            num, den = ratio.numerator, ratio.denominator
            phase_text = f"{'' if abs(num) == 1 else abs(num)}{pi}" + ("" if den == 1 else f"/{den}")
        else:
            phase_text = f"{abs(phase):g}"
        sign = "+" if phase >= 0 else "−" if unicode else "-"
        t = "t" if unicode else " t"
        unit = "N·m" if unicode else "N.m"
        return f"{amplitude:g} sin({omega:g}{t} {sign} {phase_text}) {unit}"


#: Section 4 of the paper: 0-30 s, h = 1 ms, theta_b(0) = -10 deg, tau_ex of eq. (31), Table 2.
PAPER = Scenario(PAPER_STOP_TIME, PAPER_STEP, PAPER_INITIAL_STATE, PAPER_DISTURBANCE, plant=TRUE, nominal=NOMINAL)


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
    fmus_dir, controller
        The FMUs, as in :func:`closed_loop_fmus`.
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
