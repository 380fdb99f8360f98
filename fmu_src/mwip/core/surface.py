"""The terminal sliding surface and its augmenting cubic, eqs. (23), (32)-(34) of [1]_.

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

Cubic = tuple[float, float, float, float]


def cubic_coefficients(theta_b0: float, omega_b0: float, Tf: float) -> Cubic:
    """Coefficients of the augmenting function ``v(t)``, eq. (33) of [1]_.

    ``a0 = theta_b(0)``, ``a1 = omega_b(0)``,
    ``a2 = -3 theta_b(0)/Tf^2 - 2 omega_b(0)/Tf``,
    ``a3 = 2 theta_b(0)/Tf^3 + omega_b(0)/Tf^2``, so that ``v(0) = theta_b(0)``,
    ``v'(0) = omega_b(0)`` (hence ``S(0) = 0``) and ``v(Tf) = v'(Tf) = 0``.

    ``Tf = 0`` switches the augmenting function off: ``v = 0``, the plain surface of eq. (23) with a
    reaching phase from ``S(0) = omega_b(0) + c theta_b(0)`` (what the paper's design avoids; the
    verification uses it to start outside the boundary layer).

    Parameters
    ----------
    theta_b0 : float
        Body inclination at the start time [rad].
    omega_b0 : float
        Body angular velocity at the start time [rad/s].
    Tf : float
        Convergence time [s], > 0; or 0 for no augmenting function.

    Returns
    -------
    tuple of float
        ``(a0, a1, a2, a3)``.
    """
    if Tf == 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    return (
        theta_b0,
        omega_b0,
        -3.0 * theta_b0 / (Tf * Tf) - 2.0 * omega_b0 / Tf,
        2.0 * theta_b0 / (Tf * Tf * Tf) + omega_b0 / (Tf * Tf),
    )


def reference_trajectory(t: float, a: Cubic, Tf: float) -> tuple[float, float, float]:
    """Augmenting function ``v`` and its derivatives, eq. (32) of [1]_.

    ``v(t) = a0 + a1 t + a2 t^2 + a3 t^3`` for ``0 <= t <= Tf``, and 0 after.

    Parameters
    ----------
    t : float
        Time since the start [s].
    a : tuple of float
        Coefficients of eq. (33), see :func:`cubic_coefficients`.
    Tf : float
        Convergence time [s].

    Returns
    -------
    tuple of float
        ``(v [rad], dv/dt [rad/s], d2v/dt2 [rad/s2])``.
    """
    if t > Tf:
        return (0.0, 0.0, 0.0)
    a0, a1, a2, a3 = a
    return (
        a0 + t * (a1 + t * (a2 + t * a3)),
        a1 + t * (2.0 * a2 + 3.0 * t * a3),
        2.0 * a2 + 6.0 * t * a3,
    )


def sliding_surface(theta_b: float, omega_b: float, v: float, v_dot: float, c: float) -> float:
    """Terminal sliding surface ``S = omega_b + c theta_b - v' - c v``, eq. (23) of [1]_.

    Parameters
    ----------
    theta_b : float
        Body inclination [rad].
    omega_b : float
        Body angular velocity [rad/s].
    v, v_dot : float
        Augmenting function and its derivative, eq. (32).
    c : float
        Slope [1/s], > 0.

    Returns
    -------
    float
        ``S`` [rad/s].
    """
    return omega_b + c * theta_b - v_dot - c * v


def sat(x: float) -> float:
    """Unit saturation: ``x`` clipped to ``[-1, 1]``, eq. (34) of [1]_.

    Parameters
    ----------
    x : float
        Argument (``S/phi`` in eq. (34)).

    Returns
    -------
    float
        ``sgn(x)`` for ``|x| > 1``, ``x`` otherwise.
    """
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


def switching(S: float, phi: float) -> float:
    """Switching function of the law (25): ``sat(S/phi)`` (34), or ``sgn(S)`` for ``phi == 0``.

    Parameters
    ----------
    S : float
        Sliding variable [rad/s].
    phi : float
        Boundary-layer width [rad/s], >= 0; 0 selects the discontinuous
        ``sgn`` of eq. (25) itself.

    Returns
    -------
    float
        A value in ``[-1, 1]``.
    """
    if phi > 0.0:
        return sat(S / phi)
    if S > 0.0:
        return 1.0
    if S < 0.0:
        return -1.0
    return 0.0
