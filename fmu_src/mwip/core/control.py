r"""The TSMC-NDO control law, eqs. (20), (25) and (26) of [1]_.

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

import math

from .model import mass_matrix, nonlinear_terms
from .params import Inertia
from .surface import sliding_surface, switching


def nominal_body_dynamics(k_hat: Inertia, theta_b: float, omega_b: float) -> tuple[float, float, float]:
    r"""Terms of the body equation (20) of [1]_, from the nominal model (8).

    Eliminating ``theta_w''`` from eq. (8) gives

    .. math::

        A \ddot\theta_b = f - D_2 u + \hat m_{11} \tau_{d2} - D_2 \tau_{d1},
        \quad f = \hat m_{11} \hat G_b \sin\theta_b
                  - \hat m_{12}^2 \dot\theta_b^2 \sin\theta_b \cos\theta_b .

    ``f`` is computed as ``D2 N1 - m11 N2`` from the vector ``N^`` of eq. (5),
    which is the same expression.

    Parameters
    ----------
    k_hat, theta_b, omega_b : as in :func:`tsmc_ndo_torque`

    Returns
    -------
    f : float
        ``m11 Gb sin - m12^2 omega_b^2 sin cos`` [kg.m2.N.m].
    D2 : float
        ``m11 + m12 cos(theta_b)`` [kg.m2].
    A : float
        ``det M^``, eq. (17) [kg2.m4].
    """
    m11, m12c, d2, d1 = mass_matrix(k_hat, math.cos(theta_b))
    n1, n2 = nonlinear_terms(k_hat, math.sin(theta_b), omega_b)
    return (d2 * n1 - m11 * n2, d2, m11 * d1 - m12c * d2)


def switching_gain(m11_hat: float, D2: float, gamma: float, d1: float, d2: float) -> float:
    """Switching gain ``k = gamma + m11 d2 + D2 d1``, eq. (26) of [1]_.

    ``|D2|`` is used so that the bound of Theorem 2 holds whatever the sign
    of ``D2`` (it is positive for the paper's nominal model).

    Parameters
    ----------
    m11_hat : float
        Nominal ``m11`` [kg.m2].
    D2 : float
        ``m11 + m12 cos(theta_b)`` [kg.m2].
    gamma : float
        Reaching gain, > 0 [kg2.m4/s2].
    d1, d2 : float
        Bounds of Assumption 1, eq. (24) [N.m].

    Returns
    -------
    float
        ``k`` [kg2.m4/s2].
    """
    return gamma + m11_hat * d2 + abs(D2) * d1


def tsmc_ndo_torque(
    k_hat: Inertia,
    theta_b: float,
    omega_b: float,
    reference: tuple[float, float, float],
    tau_d_hat: tuple[float, float],
    c: float,
    gamma: float,
    d1: float,
    d2: float,
    phi: float,
) -> tuple[float, float]:
    r"""The TSMC-NDO torque, eqs. (25)-(26) of [1]_ with the saturation (34).

    .. math::

        u = D_2^{-1}\left[f + \hat m_{11} \hat\tau_{d2} - D_2 \hat\tau_{d1}
            + A (c \dot\theta_b - \ddot v - c \dot v) + k\,\mathrm{sat}(S/\phi)\right]

    Parameters
    ----------
    k_hat : Inertia
        Nominal lumped constants (eq. (3) with the nominal parameters of eq. (8)).
    theta_b, omega_b : float
        Body inclination [rad] and angular velocity [rad/s].
    reference : tuple of float
        ``(v, v', v'')`` of eq. (32).
    tau_d_hat : tuple of float
        Observer estimate ``(tau_d1_hat, tau_d2_hat)`` of eq. (13) [N.m].
    c : float
        Sliding-surface slope [1/s].
    gamma : float
        Reaching gain [kg2.m4/s2].
    d1, d2 : float
        Bounds of Assumption 1 [N.m].
    phi : float
        Boundary-layer width [rad/s]; 0 gives ``sgn(S)`` as in eq. (25).

    Returns
    -------
    u : float
        Motor torque [N.m].
    S : float
        Sliding variable of eq. (23) [rad/s].
    """
    v, v_dot, v_ddot = reference
    S = sliding_surface(theta_b, omega_b, v, v_dot, c)
    f, D2, A = nominal_body_dynamics(k_hat, theta_b, omega_b)
    k = switching_gain(k_hat.m11, D2, gamma, d1, d2)
    numerator = f + k_hat.m11 * tau_d_hat[1] - D2 * tau_d_hat[0] + A * (c * omega_b - v_ddot - c * v_dot)
    return (numerator + k * switching(S, phi)) / D2, S


def tsmc_torque(
    k_hat: Inertia,
    theta_b: float,
    omega_b: float,
    reference: tuple[float, float, float],
    c: float,
    F_ratio: float,
    D: float,
    Gamma: float,
    phi: float,
) -> tuple[float, float]:
    r"""The TSMC baseline of ref. [14] of [1]_, as reconstructed on the surface (23) and the cubic (32).

    With eq. (20) written ``theta_b'' = f + b u + d``, the nominal
    ``f^ = f / A`` and ``b^ = -D2 / A`` (:func:`nominal_body_dynamics`), and no
    observer:

    .. math::

        u = \hat b^{-1}\left[-\hat f - c \dot\theta_b + \ddot v + c \dot v - K\,\mathrm{sat}(S/\phi)\right],
        \quad K = F + D + \Gamma, \quad F = F_{ratio} |\hat f| .

    This is a reconstruction: [1]_ names the parameters (F = 0.7 F^, C = 3,
    Gamma = 3, D = 0.3, phi = 0.05) but does not restate the law of [14].

    Parameters
    ----------
    k_hat, theta_b, omega_b, reference, c : as in :func:`tsmc_ndo_torque`
    F_ratio : float
        ``F / |f^|``.
    D : float
        Disturbance bound [rad/s2].
    Gamma : float
        Reaching gain [rad/s2].
    phi : float
        Boundary-layer width [rad/s]; 0 gives ``sgn``.

    Returns
    -------
    u, S : float
        Motor torque [N.m] and sliding variable [rad/s], as from :func:`tsmc_ndo_torque`.
    """
    v, v_dot, v_ddot = reference
    S = sliding_surface(theta_b, omega_b, v, v_dot, c)
    f, D2, A = nominal_body_dynamics(k_hat, theta_b, omega_b)
    f_hat, b_hat = f / A, -D2 / A
    K = F_ratio * abs(f_hat) + D + Gamma
    return (-f_hat - c * omega_b + v_ddot + c * v_dot - K * switching(S, phi)) / b_hat, S


def lqr_torque(K: tuple[float, float, float], omega_w: float, theta_b: float, omega_b: float) -> float:
    """The LQR baseline of Section 4 of [1]_: ``u = -K x``, ``x = (omega_w, theta_b, omega_b)`` of eq. (4).

    Parameters
    ----------
    K : tuple of float
        ``(K1, K2, K3)``, see :class:`~.params.LqrGains`.
    omega_w, theta_b, omega_b : float
        The state ``x``: wheel angular velocity [rad/s], body inclination [rad] and body angular
        velocity [rad/s].

    Returns
    -------
    float
        Motor torque [N.m].
    """
    return -(K[0] * omega_w + K[1] * theta_b + K[2] * omega_b)
