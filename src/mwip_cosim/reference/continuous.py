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

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.integrate import solve_ivp

from mwip.core import (
    TSMC_NDO_GAINS,
    Inertia,
    MwipParams,
    TsmcGains,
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
    tsmc_torque,
)
from mwip_cosim.scenario import CONTROLLER_OUTPUTS, PAPER, STATES, Scenario

#: Columns of :class:`ReferenceResult`.
COLUMNS = (*STATES, *CONTROLLER_OUTPUTS)


@dataclass
class ReferenceResult:
    """A dense continuous-time trajectory of the closed loop.

    Attributes
    ----------
    t : numpy.ndarray
        Times [s].
    columns : dict of str to numpy.ndarray
        :data:`COLUMNS` at ``t``.
    """

    t: np.ndarray
    columns: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class ClosedLoop:
    """The continuous-time closed loop, eqs. (4), (13), (16), (25), (31) of [1]_, as an ODE.

    The state is ``y = (theta_w, omega_w, theta_b, omega_b, z1, z2)``.

    Parameters
    ----------
    plant : MwipParams
        True parameters.
    nominal : MwipParams
        Nominal parameters of the controller and observer.
    gains : TsmcNdoGains
        Table 3 design parameters (``phi = 0`` selects ``sgn``).
    disturbance : tuple of float
        ``(amplitude, omega, phase)`` of eq. (31).
    coefficients : tuple of float
        The cubic of eq. (33); ``(0, 0, 0, 0)`` switches the augmenting
        function off (``v = 0``).
    start_time : float
        Time at which ``v`` starts [s].
    tsmc : TsmcGains or None
        If given, the loop runs the TSMC baseline (:func:`mwip.core.tsmc_torque`)
        instead of the TSMC-NDO; the observer state is still integrated, unused.
    """

    plant: MwipParams
    nominal: MwipParams
    gains: TsmcNdoGains
    disturbance: tuple[float, float, float]
    coefficients: tuple[float, float, float, float]
    start_time: float = 0.0
    tsmc: TsmcGains | None = None

    @cached_property
    def k(self) -> Inertia:
        """True lumped constants of eq. (3)."""
        return inertia(self.plant)

    @cached_property
    def k_hat(self) -> Inertia:
        """Nominal lumped constants of eq. (3)."""
        return inertia(self.nominal)

    def law(self, t: float, y: np.ndarray) -> tuple[float, float, tuple[float, float], float]:
        """The controller's outputs at ``(t, y)``.

        Parameters
        ----------
        t : float
            Time [s].
        y : numpy.ndarray
            Closed-loop state.

        Returns
        -------
        tuple
            ``(u, S, tau_d_hat, v)``.
        """
        g = self.gains
        if self.tsmc is not None:
            b = self.tsmc
            reference = reference_trajectory(t - self.start_time, self.coefficients, b.Tf)
            u, S = tsmc_torque(self.k_hat, y[2], y[3], reference, b.c, b.F_ratio, b.D, b.Gamma, b.phi)
            return u, S, (0.0, 0.0), reference[0]
        reference = reference_trajectory(t - self.start_time, self.coefficients, g.Tf)
        tau_hat = disturbance_estimate(g.X, (y[4], y[5]), y[1], y[3])
        u, S = tsmc_ndo_torque(self.k_hat, y[2], y[3], reference, tau_hat, g.c, g.gamma, g.d1, g.d2, g.phi)
        return u, S, tau_hat, reference[0]

    def external(self, t: float) -> float:
        """``tau_ex(t)`` of eq. (31) [N.m].

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        float
            The torque.
        """
        return external_torque(t, *self.disturbance)

    def plant_accelerations(self, t: float, y: np.ndarray, u: float) -> tuple[float, float]:
        """True accelerations of eq. (4) under ``u`` and ``tau_ex(t)``.

        Parameters
        ----------
        t, y
            As in :meth:`law`.
        u : float
            Motor torque [N.m].

        Returns
        -------
        tuple of float
            ``(alpha_w, alpha_b)`` [rad/s2].
        """
        p = self.plant
        return accelerations(self.k, p.Dw, p.Db, y[2], y[1], y[3], u + self.external(t))

    def rhs(self, t: float, y: np.ndarray) -> list[float]:
        """``dy/dt``.

        Parameters
        ----------
        t, y
            Time [s] and closed-loop state, as in :meth:`law`.

        Returns
        -------
        list of float
            The derivative.
        """
        u = self.law(t, y)[0]
        alpha_w, alpha_b = self.plant_accelerations(t, y, u)
        dz = observer_rhs(self.k_hat, self.gains.X, y[2], y[1], y[3], u, (y[4], y[5]))
        return [y[1], alpha_w, y[3], alpha_b, dz[0], dz[1]]

    def initial(
        self, state: tuple[float, float, float, float], tau_d_hat: tuple[float, float] = (0.0, 0.0)
    ) -> np.ndarray:
        """The closed-loop state that starts the observer at ``tau_d_hat`` (eq. 13).

        Parameters
        ----------
        state : tuple of float
            ``(theta_w, omega_w, theta_b, omega_b)``.
        tau_d_hat : tuple of float, optional
            Initial estimate [N.m].

        Returns
        -------
        numpy.ndarray
            ``y(0)``.
        """
        z0 = initial_observer_state(self.gains.X, state[1], state[3], tau_d_hat)
        return np.array([*state, *z0], dtype=float)

    def integrate(
        self, y0: np.ndarray, t_eval: np.ndarray, rtol: float = 1e-10, atol: float = 1e-12, events: list | None = None
    ) -> tuple[np.ndarray, list[float], float | None]:
        """Integrate from ``t_eval[0]`` with DOP853, split at ``Tf`` where ``v''`` jumps.

        The integration also stops, instead of crawling on, when the loop
        diverges: the body falls (``|theta_b| >= pi/2``) or the observer state
        exceeds ``1e8`` N.m.

        Parameters
        ----------
        y0 : numpy.ndarray
            State at ``t_eval[0]``.
        t_eval : numpy.ndarray
            Increasing output times [s].
        rtol, atol : float, optional
            Tolerances.
        events : list of callable, optional
            solve_ivp events; a terminal event stops the integration.

        Returns
        -------
        y : numpy.ndarray
            States at the ``t_eval`` reached, one row each.
        t_events : list of float
            Times at which the given events fired.
        diverged_at : float or None
            Time at which the loop diverged, if it did.
        """

        def diverged(t: float, y: np.ndarray) -> float:
            return min(0.5 * np.pi - abs(y[2]), 1e8 - max(abs(y[4]), abs(y[5])))

        diverged.terminal = True
        user = list(events or [])
        t_eval = np.asarray(t_eval, dtype=float)
        t0, t_end = float(t_eval[0]), float(t_eval[-1])
        t_switch = self.start_time + self.gains.Tf
        breaks = [t0, t_switch, t_end] if t0 < t_switch < t_end else [t0, t_end]
        rows, fired, stop = [], [], None
        y = np.asarray(y0, dtype=float)
        for a, b in zip(breaks[:-1], breaks[1:]):
            mask = (t_eval >= a) & ((t_eval < b) | (b == t_end))
            points = t_eval[mask] if b == t_end else np.append(t_eval[mask], b)
            sol = solve_ivp(
                self.rhs, (a, b), y, method="DOP853", t_eval=points, rtol=rtol, atol=atol, events=[*user, diverged]
            )
            if sol.status < 0:
                raise RuntimeError(f"closed-loop integration failed on [{a}, {b}]: {sol.message}")
            rows.append(sol.y[:, : min(mask.sum(), sol.y.shape[1])].T)
            fired += [float(t) for ev in sol.t_events[:-1] for t in ev]
            if sol.t_events[-1].size:
                stop = float(sol.t_events[-1][0])
            if sol.status == 1:  # a terminal event
                break
            y = sol.y[:, -1]
        return np.vstack(rows), fired, stop

    def signals(self, t: np.ndarray, y: np.ndarray) -> dict[str, np.ndarray]:
        """The columns of :data:`COLUMNS` along a trajectory.

        Parameters
        ----------
        t : numpy.ndarray
            Times [s].
        y : numpy.ndarray
            States, one row per time.

        Returns
        -------
        dict of str to numpy.ndarray
            The columns.
        """
        out = {name: y[:, i] for i, name in enumerate(COLUMNS[:4])}
        rows = [self.law(float(ti), yi) for ti, yi in zip(t, y)]
        out["u"] = np.array([r[0] for r in rows])
        out["S"] = np.array([r[1] for r in rows])
        out["tau_d1_hat"] = np.array([r[2][0] for r in rows])
        out["tau_d2_hat"] = np.array([r[2][1] for r in rows])
        out["v"] = np.array([r[3] for r in rows])
        return out


def simulate_reference(
    t_eval: np.ndarray,
    scenario: Scenario = PAPER,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    tsmc: TsmcGains | None = None,
    **changes: object,
) -> ReferenceResult:
    """Integrate the continuous-time closed loop of the paper's scenario, eqs. (4), (13), (16), (25) of [1]_.

    The cubic (33) comes from the initial state and the observer starts at
    ``tau_d_hat(0) = 0``, as in the FMUs.

    Parameters
    ----------
    t_eval : numpy.ndarray
        Increasing output times [s], starting at the start time.
    scenario : Scenario, optional
        True and nominal parameters, initial state (at ``t_eval[0]``) and disturbance;
        ``t_eval`` stands for its horizon and step.
    gains : TsmcNdoGains, optional
        Table 3 design parameters.
    rtol, atol : float, optional
        Tolerances of the DOP853 integrator.
    tsmc : TsmcGains, optional
        Run the TSMC baseline instead of the TSMC-NDO.
    **changes
        Fields of ``scenario`` replaced for this run (``plant=``, ``disturbance=`` ...), as
        :func:`dataclasses.replace` takes them.

    Returns
    -------
    ReferenceResult
        The trajectory and the controller signals at ``t_eval``.
    """
    s = replace(scenario, **changes)
    x0 = s.initial_state
    t_eval = np.asarray(t_eval, dtype=float)
    loop = ClosedLoop(
        s.plant,
        s.nominal,
        gains,
        tuple(s.disturbance),
        cubic_coefficients(x0[2], x0[3], (tsmc or gains).Tf),
        start_time=float(t_eval[0]),
        tsmc=tsmc,
    )
    y, _, diverged = loop.integrate(loop.initial(x0), t_eval, rtol=rtol, atol=atol)
    if diverged is not None:
        raise RuntimeError(f"the continuous-time closed loop diverged at t = {diverged:.6g} s")
    return ReferenceResult(t=t_eval, columns=loop.signals(t_eval, y))
