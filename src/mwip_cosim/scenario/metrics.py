"""Scalar measures of a closed-loop trajectory."""

from __future__ import annotations

import numpy as np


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
