"""The closed loop stepped in-process, without FMI: the same core objects the FMUs run.

It follows the master's Gauss-Seidel semantics exactly (plant outputs at
``t_k`` into the controller, its ``u`` back, then both step over
``[t_k, t_k + h)``), so a co-simulation of the FMUs reproduces it bit for bit.
It is the floor of what the FMI layer costs, and a check that the FMUs run
nothing but :mod:`mwip.core`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from mwip.core import TSMC_NDO_GAINS, TsmcNdoGains
from mwip.core.components import PlantModel, TsmcNdoController
from mwip_cosim.scenario import CONTROLLER_OUTPUTS, PAPER, STATES, Scenario

#: Columns of :func:`simulate_inprocess`, named as in the co-simulation CSV.
COLUMNS = ("time", *(f"plant.{name}" for name in STATES), *(f"controller.{name}" for name in CONTROLLER_OUTPUTS))


def simulate_inprocess(
    step: float,
    stop_time: float,
    scenario: Scenario = PAPER,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    max_substep: float = 1e-3,
    start_time: float = 0.0,
    plant_model: type[PlantModel] = PlantModel,
    **changes: object,
) -> np.ndarray:
    """Step the plant and the TSMC-NDO in-process with sample-and-hold coupling.

    Parameters
    ----------
    step : float
        Communication step ``h`` [s].
    stop_time : float
        End time [s]; ``stop_time - start_time`` must be a whole number of steps.
    scenario : Scenario, optional
        The plant, the controller's model, the initial state at the start and the disturbance
        (``step`` and ``stop_time`` are given apart).
    gains : TsmcNdoGains, optional
        Table 3 design parameters.
    max_substep : float, optional
        The plant's largest RK4 substep [s].
    start_time : float, optional
        Start time [s].
    plant_model : type, optional
        The plant's class: :class:`~mwip.core.components.PlantModel`, or a study's variant of it
        (:class:`~mwip_cosim.studies.integrator.Rk3Plant`).
    **changes
        Fields of ``scenario`` to replace, e.g. ``plant=NOMINAL`` (see :func:`dataclasses.replace`).

    Returns
    -------
    numpy.ndarray
        One row per ``t_k = start_time + k h``, columns :data:`COLUMNS`.
    """
    s = replace(scenario, **changes)
    n = round((stop_time - start_time) / step)
    model = plant_model(s.plant, s.initial_state, s.disturbance, max_substep)
    controller = TsmcNdoController(s.nominal, gains, start_time=start_time, inputs=s.initial_state)
    out = np.empty((n + 1, len(COLUMNS)))
    for k in range(n + 1):
        t = start_time + k * step
        for i, x in enumerate(model.state):
            controller.set_input(i, x)
        y = controller.outputs()
        out[k, 0] = t
        out[k, 1:5] = model.state
        out[k, 5:] = y
        if k == n:
            break
        model.step(t, step, y[0])
        controller.step(t, step)
    return out
