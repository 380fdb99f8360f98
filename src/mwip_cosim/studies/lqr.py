"""The LQR baseline's gain: the linearised nominal model and python-control's ``lqr``.

The state is ``x = (omega_w, theta_b, omega_b)`` (the wheel angle does not enter eq. 4), the input
``u``, and the law ``u = -K x`` (:func:`mwip.core.lqr_torque`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mwip.core import LQR_GAINS, NOMINAL, MwipParams, inertia, mass_matrix, viscous_friction

#: The paper's gain (Section 4).
#: The paper's gain ``K = [K1, K2, K3]`` (Table 2 of the LQR baseline, :data:`mwip.core.params.LQR_GAINS`).
PAPER_K = np.array([LQR_GAINS.K1, LQR_GAINS.K2, LQR_GAINS.K3])


def linearize(params: MwipParams = NOMINAL) -> tuple[np.ndarray, np.ndarray]:
    r"""Linearise eq. (4) about the upright rest state: ``x' = A x + B u``.

    At ``theta_b = 0``, ``omega = 0``: ``M(0) q'' = (u, 0) - dN/dtheta_b theta_b - F q'`` with
    ``dN/dtheta_b = (0, -Gb)`` (eq. 5) and ``F`` linear in ``q'``. ``M(0)`` comes from
    :func:`mwip.core.mass_matrix`, ``F`` from :func:`mwip.core.viscous_friction` on unit
    velocities, so the linearisation uses the one math source.

    Parameters
    ----------
    params : MwipParams, optional
        The model to linearise (the nominal one by default).

    Returns
    -------
    A : numpy.ndarray
        ``(3, 3)`` for ``x = (omega_w, theta_b, omega_b)``.
    B : numpy.ndarray
        ``(3, 1)``.
    """
    k = inertia(params)
    Minv = np.linalg.inv(np.array(mass_matrix(k, 1.0)).reshape(2, 2))
    Fw = np.array(viscous_friction(params.Dw, params.Db, 1.0, 0.0))  # F per unit omega_w
    Fb = np.array(viscous_friction(params.Dw, params.Db, 0.0, 1.0))  # F per unit omega_b
    gravity = np.array([0.0, k.Gb])  # -dN/dtheta_b at the upright state
    # q'' = Minv ((u, 0) + gravity theta_b - Fw omega_w - Fb omega_b)
    qdd_w, qdd_th, qdd_b = -Minv @ Fw, Minv @ gravity, -Minv @ Fb
    qdd_u = Minv @ np.array([1.0, 0.0])
    A = np.array(
        [
            [qdd_w[0], qdd_th[0], qdd_b[0]],
            [0.0, 0.0, 1.0],
            [qdd_w[1], qdd_th[1], qdd_b[1]],
        ]
    )
    B = np.array([[qdd_u[0]], [0.0], [qdd_u[1]]])
    return A, B


def lqr_gain(Q: Sequence[float] | np.ndarray, R: float, params: MwipParams = NOMINAL) -> np.ndarray:
    """LQR gain of the linearised model with python-control: ``u = -K x`` minimises ``int x'Qx + R u^2``.

    Parameters
    ----------
    Q : sequence of float or numpy.ndarray
        The diagonal of ``Q`` (3 values) or the full ``(3, 3)`` matrix.
    R : float
        Input weight, > 0.
    params : MwipParams, optional
        Linearised model.

    Returns
    -------
    numpy.ndarray
        ``K``, shape ``(3,)``, ordered as ``(K1, K2, K3)``.
    """
    import control

    Q = np.asarray(Q, dtype=float)
    Q = np.diag(Q) if Q.ndim == 1 else Q
    A, B = linearize(params)
    K, _, _ = control.lqr(A, B, Q, np.array([[float(R)]]))
    return np.asarray(K).ravel()


@dataclass
class InverseLqr:
    """The result of :func:`find_weights`.

    Attributes
    ----------
    Q : numpy.ndarray
        The diagonal found.
    R : float
        The input weight (fixed to 1).
    K : numpy.ndarray
        Its gain.
    relative_error : float
        ``max |K - K_target| / |K_target|``, element-wise.
    return_difference_min : float
        ``min over omega of |1 + K (j omega I - A)^-1 B|``: Kalman's condition, >= 1 for a gain
        that is LQR-optimal for some ``Q >= 0``.
    """

    Q: np.ndarray
    R: float
    K: np.ndarray
    relative_error: float
    return_difference_min: float


def return_difference_min(K: np.ndarray, params: MwipParams = NOMINAL) -> float:
    """Kalman's return difference ``min_omega |1 + K (j omega I - A)^-1 B|`` (>= 1 iff K is LQR-optimal, SISO).

    Parameters
    ----------
    K : numpy.ndarray
        Gain, shape ``(3,)``.
    params : MwipParams, optional
        Linearised model.

    Returns
    -------
    float
        The minimum over a log grid of frequencies.
    """
    A, B = linearize(params)
    values = [abs(1.0 + (K @ np.linalg.solve(1j * w * np.eye(3) - A, B)).item()) for w in np.logspace(-3, 4, 2000)]
    return float(min(values))


def find_weights(K_target: np.ndarray = PAPER_K, params: MwipParams = NOMINAL) -> InverseLqr:
    """Search a diagonal ``Q`` (with ``R = 1``) whose LQR gain reproduces ``K_target``.

    Parameters
    ----------
    K_target : numpy.ndarray, optional
        The gain to reproduce (the paper's by default).
    params : MwipParams, optional
        Linearised model.

    Returns
    -------
    InverseLqr
        The best diagonal found and how close its gain is.
    """
    from scipy.optimize import minimize

    def error(log_q: np.ndarray) -> float:
        try:
            K = lqr_gain(np.exp(log_q), 1.0, params)
        except Exception:  # no stabilising solution for these weights
            return 1e6
        return float(np.sum(((K - K_target) / K_target) ** 2))

    best = None
    for start in ([0.0, 10.0, 5.0], [5.0, 12.0, 8.0], [-2.0, 8.0, 2.0]):
        res = minimize(
            error, np.array(start), method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 4000}
        )
        if best is None or res.fun < best.fun:
            best = res
    Q = np.exp(best.x)
    K = lqr_gain(Q, 1.0, params)
    rel = float(np.max(np.abs((K - K_target) / K_target)))
    return InverseLqr(Q, 1.0, K, rel, return_difference_min(K_target, params))
