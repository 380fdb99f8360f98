r"""The MWIP plant, eqs. (3)-(5) and (31) of [1]_.

The generalised coordinates are ``q = (theta_w, theta_b)``: the wheel rotation
angle and the body inclination angle. The model is

.. math::

    M(q) \ddot q + N(q, \dot q) + F(\dot q) = \tau + \tau_{ext},
    \quad \tau = (u, 0), \quad \tau_{ext} = (\tau_{ex}, 0).

The same functions give the nominal model ``M^, N^`` when called with the
nominal :class:`~.params.Inertia` (the nominal model has no friction).

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

import math

from .params import Inertia

#: ``|theta_b|`` at which the body touches the ground [rad].
FALL_ANGLE = 0.5 * math.pi

#: The plant state ``(theta_w, omega_w, theta_b, omega_b)`` of eq. (4).
State = tuple[float, float, float, float]

#: ``(amplitude, omega, phase, offset)``: the disturbance of eq. (31) plus a constant torque [N.m].
Disturbance = tuple[float, float, float, float]


def mass_matrix(k: Inertia, cos_b: float) -> tuple[float, float, float, float]:
    """Inertia matrix ``M(q)`` of eq. (4) of [1]_, row-major.

    ``M = [[m11, m12 cos(theta_b)], [m11 + m12 cos(theta_b), m22 + m12 cos(theta_b)]]``.
    It is not symmetric: the second row is the sum of the two rows of the
    Lagrange model (1).

    Parameters
    ----------
    k : Inertia
        Lumped constants of eq. (3).
    cos_b : float
        ``cos(theta_b)``.

    Returns
    -------
    tuple of float
        ``(M11, M12, M21, M22)``.
    """
    m12c = k.m12 * cos_b
    return (k.m11, m12c, k.m11 + m12c, k.m22 + m12c)


def det_mass_matrix(k: Inertia, cos_b: float) -> float:
    """Determinant ``A = det M(q) = m11 m22 - (m12 cos(theta_b))^2``, eq. (17) of [1]_.

    Parameters
    ----------
    k, cos_b : as in :func:`mass_matrix`

    Returns
    -------
    float
        ``A`` [kg2.m4].
    """
    m11, m12, m21, m22 = mass_matrix(k, cos_b)
    return m11 * m22 - m12 * m21


def nonlinear_terms(k: Inertia, sin_b: float, omega_b: float) -> tuple[float, float]:
    """Coriolis, centrifugal and gravity vector ``N(q, dq)`` of eq. (5) of [1]_.

    ``N = (-m12 omega_b^2 sin(theta_b), -Gb sin(theta_b) - m12 omega_b^2 sin(theta_b))``.

    Parameters
    ----------
    k : as in :func:`mass_matrix`
    sin_b : float
        ``sin(theta_b)``.
    omega_b : float
        Body angular velocity [rad/s].

    Returns
    -------
    tuple of float
        ``(N1, N2)`` [N.m].
    """
    centrifugal = -k.m12 * omega_b * omega_b * sin_b
    return (centrifugal, centrifugal - k.Gb * sin_b)


def viscous_friction(Dw: float, Db: float, omega_w: float, omega_b: float) -> tuple[float, float]:
    """Viscous friction ``F(dq)`` of eq. (5) of [1]_.

    ``F = ((Dw + Db) omega_w - Db omega_b, Dw omega_w)``.

    Parameters
    ----------
    Dw, Db : float
        Viscous resistances of the ground and of the driving system [N.m.s/rad].
    omega_w, omega_b : float
        Wheel and body angular velocities [rad/s].

    Returns
    -------
    tuple of float
        ``(F1, F2)`` [N.m].
    """
    return ((Dw + Db) * omega_w - Db * omega_b, Dw * omega_w)


def external_torque(t: float, amplitude: float, omega: float, phase: float) -> float:
    """External disturbance torque ``tau_ex = amplitude sin(omega t + phase)``, eq. (31) of [1]_.

    Parameters
    ----------
    t : float
        Time [s].
    amplitude : float
        Amplitude [N.m]; 100 in [1]_.
    omega : float
        Angular frequency [rad/s]; 2 in [1]_.
    phase : float
        Phase [rad]; pi/2 in [1]_.

    Returns
    -------
    float
        ``tau_ex(t)`` [N.m].
    """
    return amplitude * math.sin(omega * t + phase)


def accelerations(
    k: Inertia,
    Dw: float,
    Db: float,
    theta_b: float,
    omega_w: float,
    omega_b: float,
    torque: float,
) -> tuple[float, float]:
    """Solve eq. (4) of [1]_ for ``(d omega_w/dt, d omega_b/dt)``.

    ``q'' = M(q)^-1 (tau + tau_ext - N(q, q') - F(q'))`` with
    ``tau + tau_ext = (torque, 0)``: the motor torque and the external
    torque act on the same row (a matched disturbance).

    Parameters
    ----------
    k : Inertia
        Lumped constants of eq. (3).
    Dw, Db : float
        Viscous resistances [N.m.s/rad]; zero for the nominal model.
    theta_b : float
        Body inclination [rad].
    omega_w, omega_b : float
        Wheel and body angular velocities [rad/s].
    torque : float
        ``u + tau_ex`` [N.m].

    Returns
    -------
    tuple of float
        ``(alpha_w, alpha_b)`` [rad/s2].
    """
    cos_b = math.cos(theta_b)
    m11, m12, m21, m22 = mass_matrix(k, cos_b)
    n1, n2 = nonlinear_terms(k, math.sin(theta_b), omega_b)
    f1, f2 = viscous_friction(Dw, Db, omega_w, omega_b)
    b1 = torque - n1 - f1
    b2 = -n2 - f2
    det = m11 * m22 - m12 * m21
    return ((m22 * b1 - m12 * b2) / det, (m11 * b2 - m21 * b1) / det)


def plant_derivatives(k: Inertia, Dw: float, Db: float, state: State, torque: float) -> State:
    """State derivative of eq. (4) of [1]_ in first-order form.

    Parameters
    ----------
    k, Dw, Db, torque : as in :func:`accelerations`
    state : tuple of float
        ``(theta_w, omega_w, theta_b, omega_b)``.

    Returns
    -------
    tuple of float
        ``(omega_w, alpha_w, omega_b, alpha_b)``.
    """
    _, omega_w, theta_b, omega_b = state
    alpha_w, alpha_b = accelerations(k, Dw, Db, theta_b, omega_w, omega_b, torque)
    return (omega_w, alpha_w, omega_b, alpha_b)


def rk4_step(
    k: Inertia, Dw: float, Db: float, t: float, state: State, h: float, u: float, disturbance: Disturbance
) -> State:
    """One classical Runge-Kutta step of eq. (4) of [1]_.

    ``u`` is held over the step (the co-simulation's sample-and-hold); the
    external torque of eq. (31) is evaluated at the stage times.

    Parameters
    ----------
    k, Dw, Db : as in :func:`accelerations`
    t : float
        Time at the start of the step [s].
    state : tuple of float
        ``(theta_w, omega_w, theta_b, omega_b)`` at ``t``.
    h : float
        Step size [s].
    u : float
        Motor torque held over the step [N.m].
    disturbance : tuple of float
        ``(amplitude, omega, phase, offset)``: eq. (31) plus a constant
        ``offset`` [N.m] (the plant FMU's ``tau_ext`` input).

    Returns
    -------
    tuple of float
        The state at ``t + h``.
    """
    amplitude, omega, phase, offset = disturbance
    x0, x1, x2, x3 = state
    half = 0.5 * h
    u_mid = u + offset + external_torque(t + half, amplitude, omega, phase)
    a1, b1 = accelerations(k, Dw, Db, x2, x1, x3, u + offset + external_torque(t, amplitude, omega, phase))
    w2, t2, o2 = x1 + half * a1, x2 + half * x3, x3 + half * b1
    a2, b2 = accelerations(k, Dw, Db, t2, w2, o2, u_mid)
    w3, t3, o3 = x1 + half * a2, x2 + half * o2, x3 + half * b2
    a3, b3 = accelerations(k, Dw, Db, t3, w3, o3, u_mid)
    w4, t4, o4 = x1 + h * a3, x2 + h * o3, x3 + h * b3
    a4, b4 = accelerations(k, Dw, Db, t4, w4, o4, u + offset + external_torque(t + h, amplitude, omega, phase))
    sixth = h / 6.0
    return (
        x0 + sixth * (x1 + 2.0 * w2 + 2.0 * w3 + w4),
        x1 + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
        x2 + sixth * (x3 + 2.0 * o2 + 2.0 * o3 + o4),
        x3 + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
    )


def substep_count(h: float, max_substep: float) -> int:
    """Equal substeps in which a communication step integrates eq. (4) of [1]_: ``n = ceil(h / max_substep)``, >= 1.

    A step that is a whole number of substeps up to rounding (``h / max_substep`` a hair above an
    integer) takes that number.

    Parameters
    ----------
    h : float
        Communication step [s], > 0.
    max_substep : float
        Largest substep [s], > 0.

    Returns
    -------
    int
        ``n``; each substep is ``h / n``.
    """
    return max(1, math.ceil(h / max_substep - 1e-9))


def plant_advance(
    k: Inertia,
    Dw: float,
    Db: float,
    t: float,
    state: State,
    h: float,
    u: float,
    disturbance: Disturbance,
    max_substep: float,
) -> tuple[State, float | None]:
    """Advance the plant, eq. (4) of [1]_, over one communication step in equal RK4 substeps.

    The step is cut into :func:`substep_count` equal substeps. When
    ``|theta_b|`` reaches ``pi/2`` inside a substep, the body has fallen:
    the crossing is located by linear interpolation within that substep,
    ``theta_b`` is set to exactly ``+-pi/2``, both angular velocities to zero,
    and integration stops. The caller keeps the state frozen from then on
    (the body lies on the ground and the wheel is blocked), so no value ever
    leaves the physical range.

    Parameters
    ----------
    k, Dw, Db, t, state, u, disturbance : as in :func:`rk4_step`
        Here ``k``, ``Dw`` and ``Db`` are those of the true parameters.
    h : float
        Communication step [s], > 0.
    max_substep : float
        Largest internal substep [s], > 0.

    Returns
    -------
    state : tuple of float
        The state at ``t + h``, or at the fall.
    t_fall : float or None
        Time of the fall, or None if the body did not fall.
    """
    n = substep_count(h, max_substep)
    dt = h / n
    for i in range(n):
        ti = t + i * dt
        new = rk4_step(k, Dw, Db, ti, state, dt, u, disturbance)
        if abs(new[2]) >= FALL_ANGLE:
            edge = math.copysign(FALL_ANGLE, new[2])
            s = (edge - state[2]) / (new[2] - state[2])
            theta_w = state[0] + s * (new[0] - state[0])
            return (theta_w, 0.0, edge, 0.0), ti + s * dt
        state = new
    return state, None
