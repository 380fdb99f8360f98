"""What is measured of a closed-loop run: the late error, the trajectory metrics, the true lumped disturbance."""

from __future__ import annotations

import numpy as np

from mwip.core import (
    NOMINAL,
    PAPER_DISTURBANCE,
    TRUE,
    MwipParams,
    accelerations,
    external_torque,
    inertia,
    lumped_disturbance,
)


def late_max_abs(t: np.ndarray, x: np.ndarray, t_from: float = 5.0) -> float:
    """``max |x(t)|`` over ``t >= t_from``: the late (steady) error.

    Parameters
    ----------
    t : numpy.ndarray
        Times [s].
    x : numpy.ndarray
        Signal at ``t``.
    t_from : float, optional
        Start of the window [s]; 5 s, as in Fig. 6 of the paper.

    Returns
    -------
    float
        The maximum, or NaN if the window is empty.
    """
    window = np.asarray(t) >= t_from
    return float(np.max(np.abs(np.asarray(x)[window]))) if window.any() else float("nan")


def trajectory_metrics(
    t: np.ndarray, theta_b: np.ndarray, u: np.ndarray, omega_w: np.ndarray, t_from: float = 5.0
) -> dict[str, float]:
    """The measures of the paper's comparison, computed on a uniform grid by the trapezoidal rule.

    Parameters
    ----------
    t : numpy.ndarray
        Uniform times [s].
    theta_b : numpy.ndarray
        Body angle [rad].
    u : numpy.ndarray
        Torque [N.m] (held over each step, so ``TV`` counts its jumps).
    omega_w : numpy.ndarray
        Wheel speed [rad/s].
    t_from : float, optional
        Start of the steady window [s].

    Returns
    -------
    dict of str to float
        ``late_max_abs_theta_b`` [rad] (t >= t_from), ``IAE_theta_b`` [rad.s], ``ISE_theta_b`` [rad2.s],
        ``RMS_theta_b_late`` [rad] (t >= t_from), ``max_abs_u`` [N.m], ``int_u2`` [N2.m2.s],
        ``TV_u_per_s`` [N.m/s] (total variation of u per second: the chattering measure), and
        ``omega_w_end`` [rad/s].
    """
    t, theta_b, u, omega_w = (np.asarray(x, dtype=float) for x in (t, theta_b, u, omega_w))
    late = t >= t_from
    duration = t[-1] - t[0]
    return {
        "late_max_abs_theta_b": late_max_abs(t, theta_b, t_from),
        "IAE_theta_b": float(np.trapezoid(np.abs(theta_b), t)),
        "ISE_theta_b": float(np.trapezoid(theta_b**2, t)),
        "RMS_theta_b_late": float(np.sqrt(np.trapezoid(theta_b[late] ** 2, t[late]) / (t[late][-1] - t[late][0])))
        if late.sum() > 1
        else float("nan"),
        "max_abs_u": float(np.max(np.abs(u))),
        "int_u2": float(np.trapezoid(u**2, t)),
        "TV_u_per_s": float(np.sum(np.abs(np.diff(u))) / duration),
        "omega_w_end": float(omega_w[-1]),
    }


def sampled_disturbance(
    t: np.ndarray,
    columns: dict[str, np.ndarray],
    plant: MwipParams = TRUE,
    nominal: MwipParams = NOMINAL,
    disturbance: tuple[float, float, float] = PAPER_DISTURBANCE,
) -> tuple[np.ndarray, np.ndarray]:
    """The true lumped disturbance at the communication points of a co-simulation, and the observer error.

    At ``t_k`` the plant holds ``u_k``; its acceleration (eq. 4) under
    ``u_k + tau_ex(t_k)`` gives ``tau_d`` through eq. (8).

    Parameters
    ----------
    t : numpy.ndarray
        Communication points [s].
    columns : dict of str to numpy.ndarray
        ``plant.*`` and ``controller.*`` columns of the co-simulation.
    plant : MwipParams, optional
        True parameters.
    nominal : MwipParams, optional
        The observer's model.
    disturbance : tuple of float, optional
        Eq. (31).

    Returns
    -------
    tau_d : numpy.ndarray
        ``(n, 2)`` true lumped disturbance [N.m].
    tau_tilde : numpy.ndarray
        ``(n, 2)`` observer error [N.m].
    """
    k, k_hat = inertia(plant), inertia(nominal)
    out = []
    for i, ti in enumerate(t):
        tb, ww, wb = columns["plant.theta_b"][i], columns["plant.omega_w"][i], columns["plant.omega_b"][i]
        u = columns["controller.u"][i]
        aw, ab = accelerations(k, plant.Dw, plant.Db, tb, ww, wb, u + external_torque(float(ti), *disturbance))
        out.append(lumped_disturbance(k_hat, tb, wb, aw, ab, u))
    tau_d = np.array(out)
    tau_hat = np.column_stack([columns["controller.tau_d1_hat"], columns["controller.tau_d2_hat"]])
    return tau_d, tau_d - tau_hat
