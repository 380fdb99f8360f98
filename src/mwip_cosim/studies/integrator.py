"""Does the plant need RK4? The paper's loop with RK4 and with RK3 substeps, against a fine reference.

The plant FMU integrates eq. (4) by classical RK4 in substeps of at most ``max_substep`` = 1 ms
(:func:`mwip.core.model.plant_advance`): four right-hand sides per substep. Kutta's third-order
rule needs three. This study runs the paper's closed loop in-process (:func:`~mwip_cosim.reference.
inprocess.simulate_inprocess`, the FMUs' own core objects and Gauss-Seidel semantics) three ways:

- **fine**: RK4 in substeps of ``fine_substep`` (10 µs by default): the plant integrated far below
  the 1 ms step, on the same sample-and-hold of ``u``, so it differs from the others only by their
  integration error;
- **RK4**: the FMU's integrator and substep;
- **RK3**: Kutta's rule on the same substeps, the only change.

and reports, against the fine run, the late error ``max |theta_b|`` over ``t >= 5 s`` (:data:`LATE_FROM`), the largest
deviations of ``theta_b`` and ``theta_w`` and the final ``theta_w``, and what one plant step costs
with each rule in plain Python (the same ``u`` sequence replayed). Kutta's rule lives here, not in
:mod:`mwip.core`: the FMUs run RK4 (docs/performance.md gives the decision).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mwip.core.components import PlantModel
from mwip.core.model import FALL_ANGLE, State, accelerations, external_torque, substep_count
from mwip.core.params import Inertia

#: Start of the late window [s], as in the paper's late error (half the run for a run shorter than twice it).
LATE_FROM = 5.0

#: The FMU's substep, and the fine reference's [s].
FMU_SUBSTEP = 1e-3
FINE_SUBSTEP = 1e-5


def rk3_step(
    k: Inertia,
    Dw: float,
    Db: float,
    t: float,
    state: State,
    h: float,
    u: float,
    disturbance: tuple[float, float, float, float],
) -> State:
    """One step of Kutta's third-order rule on eq. (4), with the arguments of :func:`mwip.core.model.rk4_step`.

    ``k1 = f(t, x)``, ``k2 = f(t + h/2, x + h/2 k1)``, ``k3 = f(t + h, x - h k1 + 2 h k2)``,
    ``x(t + h) = x + h/6 (k1 + 4 k2 + k3)``.

    Parameters
    ----------
    k, Dw, Db, t, state, h, u, disturbance
        As for :func:`mwip.core.model.rk4_step`.

    Returns
    -------
    tuple of float
        The state at ``t + h``.
    """
    amplitude, omega, phase, offset = disturbance
    x0, x1, x2, x3 = state
    half = 0.5 * h
    # Unrolled as rk4_step is, so that the cost comparison is of the rules, not of the code.
    a1, b1 = accelerations(k, Dw, Db, x2, x1, x3, u + offset + external_torque(t, amplitude, omega, phase))
    w2, t2, o2 = x1 + half * a1, x2 + half * x3, x3 + half * b1
    a2, b2 = accelerations(k, Dw, Db, t2, w2, o2, u + offset + external_torque(t + half, amplitude, omega, phase))
    w3, t3, o3 = x1 - h * a1 + 2.0 * h * a2, x2 - h * x3 + 2.0 * h * o2, x3 - h * b1 + 2.0 * h * b2
    a3, b3 = accelerations(k, Dw, Db, t3, w3, o3, u + offset + external_torque(t + h, amplitude, omega, phase))
    sixth = h / 6.0
    return (
        x0 + sixth * (x1 + 4.0 * w2 + w3),
        x1 + sixth * (a1 + 4.0 * a2 + a3),
        x2 + sixth * (x3 + 4.0 * o2 + o3),
        x3 + sixth * (b1 + 4.0 * b2 + b3),
    )


class Rk3Plant(PlantModel):
    """:class:`~mwip.core.components.PlantModel` with Kutta's third-order substeps (the study's only change).

    The same substeps, :func:`~mwip.core.model.substep_count` per step. No fall handling: the study's runs do not
    fall, and a fall stops it.

    Parameters
    ----------
    params, initial_state, disturbance, max_substep
        As for :class:`~mwip.core.components.PlantModel`.
    """

    def step(self, t: float, h: float, u: float, tau_ext: float = 0.0) -> bool:
        """Advance from ``t`` to ``t + h`` with ``u`` and ``tau_ext`` held (arguments as :meth:`PlantModel.step`).

        Returns
        -------
        bool
            False: the body did not fall.

        Raises
        ------
        RuntimeError
            If ``|theta_b|`` reached pi/2 (outside the study's domain).
        """
        n = substep_count(h, self.max_substep)
        dt = h / n
        disturbance = (*self.disturbance, tau_ext)
        for i in range(n):
            self.state = rk3_step(self.k, self.Dw, self.Db, t + i * dt, self.state, dt, u, disturbance)
        if abs(self.state[2]) >= FALL_ANGLE:
            raise RuntimeError(f"the body fell by t = {t + h!r} s: outside the integrator study's domain")
        return False


#: Steps of a run whose torques are replayed to time a plant step (open loop: the body falls later).
REPLAYED_STEPS = 1000


def _per_step_cost(make_plant: Callable[[], Any], times: np.ndarray, torques: np.ndarray, h: float) -> float:
    """µs per plant step, the best of 5 replays of the first torques of a run, each on a fresh plant."""
    pairs = list(zip(times[:REPLAYED_STEPS].tolist(), torques[:REPLAYED_STEPS].tolist()))
    best = math.inf
    for _ in range(5):
        plant = make_plant()
        start = time.perf_counter()
        for t, u in pairs:
            plant.step(t, h, u)
        best = min(best, time.perf_counter() - start)
    return best / len(pairs) * 1e6


def integrator_study(
    stop_time: float = 30.0,
    step: float = 1e-3,
    fine_substep: float = FINE_SUBSTEP,
    fmu_plant: Callable[[], Any] | None = None,
) -> dict:
    """RK4 and RK3 at the FMU's substep against the fine RK4 run, on the paper's loop.

    Parameters
    ----------
    stop_time : float, optional
        End time [s].
    step : float, optional
        Communication step [s].
    fine_substep : float, optional
        The reference's substep [s].
    fmu_plant : callable, optional
        Returns a fresh plant core object of the plant FMU (its compiled core where it has one,
        :func:`~.step_cost.fmu_core`): its RK4 step is timed on the same replay.

    Returns
    -------
    dict
        ``fine`` (its late error and final ``theta_w``), and per rule (``RK4``, ``RK3``):
        ``late_max_abs_theta_b`` [rad], ``late_relative_to_fine``, ``max_abs_dtheta_b`` and
        ``max_abs_dtheta_w`` [rad] against the fine run, ``theta_w_end_minus_fine`` [rad] and
        ``us_per_plant_step`` (plain Python); ``rk3_over_rk4_cost``; with ``fmu_plant``,
        ``fmu_rk4_us_per_plant_step`` and ``rk3_saving_us_in_fmu`` (that cost times one minus the ratio).
    """
    from mwip_cosim.reference.inprocess import COLUMNS, simulate_inprocess
    from mwip_cosim.scenario import PAPER

    columns = {name: i for i, name in enumerate(COLUMNS)}
    runs = {
        "fine": simulate_inprocess(step, stop_time, max_substep=fine_substep),
        "RK4": simulate_inprocess(step, stop_time, max_substep=FMU_SUBSTEP),
        "RK3": simulate_inprocess(step, stop_time, max_substep=FMU_SUBSTEP, plant_model=Rk3Plant),
    }
    t = runs["fine"][:, columns["time"]]
    late = t >= min(LATE_FROM, 0.5 * stop_time)

    def angle(run: str, name: str) -> np.ndarray:
        return runs[run][:, columns[f"plant.{name}"]]

    fine_late = float(np.max(np.abs(angle("fine", "theta_b")[late])))
    result: dict = {
        "stop_time_s": stop_time,
        "step_s": step,
        "fine_substep_s": fine_substep,
        "fmu_substep_s": FMU_SUBSTEP,
        "fine": {"late_max_abs_theta_b": fine_late, "theta_w_end": float(angle("fine", "theta_w")[-1])},
    }
    torques = runs["RK4"][:-1, columns["controller.u"]]
    s = PAPER
    for rule, model in (("RK4", PlantModel), ("RK3", Rk3Plant)):

        def make(model: type[PlantModel] = model) -> PlantModel:
            return model(s.plant, s.initial_state, s.disturbance, FMU_SUBSTEP)

        late_error = float(np.max(np.abs(angle(rule, "theta_b")[late])))
        result[rule] = {
            "late_max_abs_theta_b": late_error,
            "late_relative_to_fine": late_error / fine_late - 1.0,
            "max_abs_dtheta_b": float(np.max(np.abs(angle(rule, "theta_b") - angle("fine", "theta_b")))),
            "max_abs_dtheta_w": float(np.max(np.abs(angle(rule, "theta_w") - angle("fine", "theta_w")))),
            "theta_w_end_minus_fine": float(angle(rule, "theta_w")[-1] - angle("fine", "theta_w")[-1]),
            "us_per_plant_step": _per_step_cost(make, t[:-1], torques, step),
        }
    ratio = result["rk3_over_rk4_cost"] = result["RK3"]["us_per_plant_step"] / result["RK4"]["us_per_plant_step"]
    if fmu_plant is not None:
        fmu = result["fmu_rk4_us_per_plant_step"] = _per_step_cost(fmu_plant, t[:-1], torques, step)
        result["rk3_saving_us_in_fmu"] = (1.0 - ratio) * fmu
    return result
