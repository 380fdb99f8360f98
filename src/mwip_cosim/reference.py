"""Monolithic continuous-time reference of the TSMC-NDO closed loop.

The plant, the observer and the law are integrated together as one ODE by
:func:`scipy.integrate.solve_ivp` at tight tolerances, from the same math as
the FMUs (:mod:`mwip.core`). ``u`` is evaluated continuously, so this is the
limit of the co-simulation as the communication step goes to zero.

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from mwip.core import (
    NOMINAL,
    PAPER_DISTURBANCE,
    PAPER_INITIAL_STATE,
    TRUE,
    TSMC_NDO_GAINS,
    MwipParams,
    TsmcNdoGains,
    accelerations,
    cubic_coefficients,
    disturbance_estimate,
    external_torque,
    inertia,
    initial_observer_state,
    observer_rhs,
    reference_trajectory,
    tsmc_ndo_torque,
)


@dataclass
class ReferenceResult:
    """A dense continuous-time trajectory of the closed loop.

    Attributes
    ----------
    t : numpy.ndarray
        Times [s].
    columns : dict of str to numpy.ndarray
        ``theta_w, omega_w, theta_b, omega_b, u, S, tau_d1_hat, tau_d2_hat, v``
        at ``t``.
    """

    t: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)


def simulate_reference(
    t_eval: np.ndarray,
    plant: MwipParams = TRUE,
    nominal: MwipParams = NOMINAL,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    initial_state: tuple[float, float, float, float] = PAPER_INITIAL_STATE,
    disturbance: tuple[float, float, float] = PAPER_DISTURBANCE,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> ReferenceResult:
    """Integrate the continuous-time closed loop, eqs. (4), (13), (16), (25) of [1]_.

    The state is ``(theta_w, omega_w, theta_b, omega_b, z1, z2)``. The
    integration is split at ``Tf``, where ``v''`` jumps (eq. 32), so the
    adaptive solver never steps across the discontinuity.

    Parameters
    ----------
    t_eval : numpy.ndarray
        Increasing output times [s], starting at the start time.
    plant : MwipParams, optional
        True parameters.
    nominal : MwipParams, optional
        Nominal parameters of the controller and observer.
    gains : TsmcNdoGains, optional
        Table 3 design parameters.
    initial_state : tuple of float, optional
        ``(theta_w, omega_w, theta_b, omega_b)`` at ``t_eval[0]``.
    disturbance : tuple of float, optional
        ``(amplitude, omega, phase)`` of eq. (31).
    rtol, atol : float, optional
        Tolerances of the DOP853 integrator.

    Returns
    -------
    ReferenceResult
        The trajectory and the controller signals at ``t_eval``.
    """
    t_eval = np.asarray(t_eval, dtype=float)
    t0 = float(t_eval[0])
    k, k_hat = inertia(plant), inertia(nominal)
    X = gains.X
    _, omega_w0, theta_b0, omega_b0 = initial_state
    coefficients = cubic_coefficients(theta_b0, omega_b0, gains.Tf)
    z0 = initial_observer_state(X, omega_w0, omega_b0)
    amplitude, omega, phase = disturbance

    def law(t: float, y: np.ndarray) -> tuple[float, float, tuple[float, float], float]:
        reference = reference_trajectory(t - t0, coefficients, gains.Tf)
        tau_hat = disturbance_estimate(X, (y[4], y[5]), y[1], y[3])
        u, S = tsmc_ndo_torque(
            k_hat, y[2], y[3], reference, tau_hat, gains.c, gains.gamma, gains.d1, gains.d2, gains.phi
        )
        return u, S, tau_hat, reference[0]

    def rhs(t: float, y: np.ndarray) -> list[float]:
        u = law(t, y)[0]
        alpha_w, alpha_b = accelerations(
            k, plant.Dw, plant.Db, y[2], y[1], y[3], u + external_torque(t, amplitude, omega, phase)
        )
        dz = observer_rhs(k_hat, X, y[2], y[1], y[3], u, (y[4], y[5]))
        return [y[1], alpha_w, y[3], alpha_b, dz[0], dz[1]]

    y = np.array([*initial_state, *z0], dtype=float)
    t_end = float(t_eval[-1])
    breaks = [t0, t0 + gains.Tf, t_end] if t0 + gains.Tf < t_end else [t0, t_end]
    out = np.empty((t_eval.size, 6))
    for a, b in zip(breaks[:-1], breaks[1:]):
        mask = (t_eval >= a) & ((t_eval < b) | (b == t_end))
        points = t_eval[mask] if b == t_end else np.append(t_eval[mask], b)
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", t_eval=points, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"reference integration failed on [{a}, {b}]: {sol.message}")
        out[mask] = sol.y[:, : mask.sum()].T
        y = sol.y[:, -1]
    columns = {name: out[:, i] for i, name in enumerate(("theta_w", "omega_w", "theta_b", "omega_b"))}
    signals = []
    for t, row in zip(t_eval, out):
        u, S, tau_hat, v = law(float(t), row)
        signals.append((u, S, tau_hat[0], tau_hat[1], v))
    signals = np.array(signals)
    for i, name in enumerate(("u", "S", "tau_d1_hat", "tau_d2_hat", "v")):
        columns[name] = signals[:, i]
    return ReferenceResult(t=t_eval, columns=columns)
