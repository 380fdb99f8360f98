r"""The nonlinear disturbance observer, eqs. (13)-(18) of [1]_.

The observer estimates the lumped disturbance ``tau_d`` of eqs. (7)-(8),

.. math::

    \hat M(q) \ddot q + \hat N(q, \dot q) = \tau + \tau_d,

without measuring ``q''``, through the auxiliary state ``z``:

.. math::

    \hat\tau_d = z + X \dot q, \qquad
    \dot z = X \hat M^{-1}(q) \left[\hat N(q, \dot q) - \tau - X \dot q - z\right].

``X = [[c1, c2], [c3, c4]]`` is passed row-major as a 4-tuple.

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

import math

from .model import mass_matrix, nonlinear_terms
from .params import Inertia

Matrix2 = tuple[float, float, float, float]


def inverse_mass_matrix(k_hat: Inertia, cos_b: float) -> Matrix2:
    """Inverse of the nominal inertia matrix, eq. (18) of [1]_.

    ``M^-1 = A^-1 [[D1, -m12 cos(theta_b)], [-D2, m11]]`` with
    ``D1 = m22 + m12 cos(theta_b)``, ``D2 = m11 + m12 cos(theta_b)`` and
    ``A`` of eq. (17).

    Parameters
    ----------
    k_hat : Inertia
        Nominal lumped constants of eq. (8).
    cos_b : float
        ``cos(theta_b)``.

    Returns
    -------
    tuple of float
        ``M^-1`` row-major [1/(kg.m2)].
    """
    m11, m12, d2, d1 = mass_matrix(k_hat, cos_b)
    det = m11 * d1 - m12 * d2
    return (d1 / det, -m12 / det, -d2 / det, m11 / det)


def _matmul(a: Matrix2, b: Matrix2) -> Matrix2:
    return (
        a[0] * b[0] + a[1] * b[2],
        a[0] * b[1] + a[1] * b[3],
        a[2] * b[0] + a[3] * b[2],
        a[2] * b[1] + a[3] * b[3],
    )


def observer_gain(k_hat: Inertia, X: Matrix2, cos_b: float) -> Matrix2:
    """Observer gain ``L(q) = X M^-1(q)``, eq. (14) of [1]_.

    Parameters
    ----------
    k_hat, cos_b : as in :func:`inverse_mass_matrix`
    X : tuple of float
        ``(c1, c2, c3, c4)`` of eq. (15).

    Returns
    -------
    tuple of float
        ``L`` row-major [1/s].
    """
    return _matmul(X, inverse_mass_matrix(k_hat, cos_b))


def disturbance_estimate(X: Matrix2, z: tuple[float, float], omega_w: float, omega_b: float) -> tuple[float, float]:
    """Disturbance estimate ``tau_d_hat = z + X q'``, eq. (13) of [1]_.

    Parameters
    ----------
    X : tuple of float
        ``(c1, c2, c3, c4)`` of eq. (15).
    z : tuple of float
        Observer state [N.m].
    omega_w, omega_b : float
        Angular velocities [rad/s].

    Returns
    -------
    tuple of float
        ``(tau_d1_hat, tau_d2_hat)`` [N.m].
    """
    return (z[0] + X[0] * omega_w + X[1] * omega_b, z[1] + X[2] * omega_w + X[3] * omega_b)


def initial_observer_state(
    X: Matrix2, omega_w: float, omega_b: float, tau_d_hat: tuple[float, float] = (0.0, 0.0)
) -> tuple[float, float]:
    """Observer state ``z = tau_d_hat - X q'`` that starts from a given estimate, eq. (13) of [1]_.

    Parameters
    ----------
    X : as in :func:`observer_gain`
    omega_w, omega_b : float
        Angular velocities at the start [rad/s].
    tau_d_hat : tuple of float, optional
        Initial estimate [N.m]; zero by default.

    Returns
    -------
    tuple of float
        ``z(0)`` [N.m].
    """
    return (tau_d_hat[0] - X[0] * omega_w - X[1] * omega_b, tau_d_hat[1] - X[2] * omega_w - X[3] * omega_b)


def _driving_term(
    k_hat: Inertia, X: Matrix2, theta_b: float, omega_w: float, omega_b: float, u: float
) -> tuple[float, float]:
    """``w = N^(q, q') - tau - X q'``, so that eq. (16) reads ``z' = L(q) (w - z)``."""
    n1, n2 = nonlinear_terms(k_hat, math.sin(theta_b), omega_b)
    return (n1 - u - X[0] * omega_w - X[1] * omega_b, n2 - X[2] * omega_w - X[3] * omega_b)


def observer_rhs(
    k_hat: Inertia,
    X: Matrix2,
    theta_b: float,
    omega_w: float,
    omega_b: float,
    u: float,
    z: tuple[float, float],
) -> tuple[float, float]:
    """Observer dynamics ``z' = X M^-1(q) [N^(q, q') - tau - X q' - z]``, eqs. (16) and (18) of [1]_.

    Parameters
    ----------
    k_hat, X : as in :func:`observer_gain`
    theta_b : float
        Body inclination [rad].
    omega_w, omega_b, z : as in :func:`disturbance_estimate`
    u : float
        Motor torque, ``tau = (u, 0)`` [N.m].

    Returns
    -------
    tuple of float
        ``dz/dt`` [N.m/s].
    """
    L = observer_gain(k_hat, X, math.cos(theta_b))
    w1, w2 = _driving_term(k_hat, X, theta_b, omega_w, omega_b, u)
    e1, e2 = w1 - z[0], w2 - z[1]
    return (L[0] * e1 + L[1] * e2, L[2] * e1 + L[3] * e2)


def observer_trapezoid_step(
    k_hat: Inertia,
    X: Matrix2,
    sample0: tuple[float, float, float],
    sample1: tuple[float, float, float],
    u: float,
    z0: tuple[float, float],
    h: float,
) -> tuple[float, float]:
    r"""Integrate eq. (16) of [1]_ over one communication step by the trapezoidal rule.

    The measurements ``(theta_b, omega_w, omega_b)`` are known only at the two
    ends of the step, ``sample0`` at ``t_k`` and ``sample1`` at ``t_k + h``;
    the torque ``u`` is held over the step. The trapezoidal rule uses both
    ends, which removes the first-order error of integrating with the inputs
    held at ``t_k``. Eq. (16) is linear in ``z``, so the implicit step is
    solved exactly:

    .. math::

        (I + \tfrac h2 L_1) z_1 = z_0 + \tfrac h2 L_0 (w_0 - z_0) + \tfrac h2 L_1 w_1 .

    The rule is A-stable: for any ``h`` the error mode is damped by
    ``(1 - h\lambda/2)/(1 + h\lambda/2)`` per step for each eigenvalue
    ``\lambda`` of ``L``. With ``X = 2000 I`` the fastest ``\lambda`` is about
    200 1/s, so ``h`` up to 10 ms keeps that factor below 1/3 in magnitude.

    Parameters
    ----------
    k_hat, X : as in :func:`observer_gain`
    sample0, sample1 : tuple of float
        ``(theta_b, omega_w, omega_b)`` at ``t_k`` and ``t_k + h``.
    u : float
        Motor torque held over the step [N.m].
    z0 : tuple of float
        Observer state at ``t_k`` [N.m].
    h : float
        Step [s].

    Returns
    -------
    tuple of float
        Observer state at ``t_k + h`` [N.m].
    """
    half = 0.5 * h
    L0 = observer_gain(k_hat, X, math.cos(sample0[0]))
    L1 = observer_gain(k_hat, X, math.cos(sample1[0]))
    w0 = _driving_term(k_hat, X, sample0[0], sample0[1], sample0[2], u)
    w1 = _driving_term(k_hat, X, sample1[0], sample1[1], sample1[2], u)
    e1, e2 = w0[0] - z0[0], w0[1] - z0[1]
    r1 = z0[0] + half * (L0[0] * e1 + L0[1] * e2 + L1[0] * w1[0] + L1[1] * w1[1])
    r2 = z0[1] + half * (L0[2] * e1 + L0[3] * e2 + L1[2] * w1[0] + L1[3] * w1[1])
    a, b, c, d = 1.0 + half * L1[0], half * L1[1], half * L1[2], 1.0 + half * L1[3]
    det = a * d - b * c
    return ((d * r1 - b * r2) / det, (a * r2 - c * r1) / det)


def lumped_disturbance(
    k_hat: Inertia, theta_b: float, omega_b: float, alpha_w: float, alpha_b: float, u: float
) -> tuple[float, float]:
    """The lumped disturbance ``tau_d = M^(q) q'' + N^(q, q') - tau`` that eq. (8) of [1]_ defines.

    Given the true accelerations ``q''`` (eq. 4 with the true parameters),
    this is the disturbance that the observer estimates: eq. (7) written
    through eq. (8), so no ``Delta M`` or ``Delta N`` is needed.

    Parameters
    ----------
    k_hat, theta_b, u : as in :func:`observer_rhs`
    omega_b : float
        Body angular velocity [rad/s].
    alpha_w, alpha_b : float
        True accelerations ``q''`` [rad/s2], of eq. (4) with the true parameters.

    Returns
    -------
    tuple of float
        ``(tau_d1, tau_d2)`` [N.m].
    """
    m11, m12, m21, m22 = mass_matrix(k_hat, math.cos(theta_b))
    n1, n2 = nonlinear_terms(k_hat, math.sin(theta_b), omega_b)
    return (m11 * alpha_w + m12 * alpha_b + n1 - u, m21 * alpha_w + m22 * alpha_b + n2)
