"""Sampled-data components: the plant and the TSMC-NDO as stepping objects.

These are what the FMUs run: each FMU adapter owns one of these objects and
maps its FMI variables onto it. The master's in-process loop and the tests
drive the same objects directly.

Coupling semantics (sample-and-hold): the plant holds ``u`` constant over a
communication step ``[t_k, t_k + h)``; the controller sees the plant only at
the communication points ``t_k``.

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

import math

from .control import lqr_torque, tsmc_ndo_torque, tsmc_torque
from .model import State, plant_advance, substep_count
from .observer import disturbance_estimate, initial_observer_state, observer_trapezoid_step
from .params import LqrGains, MwipParams, TsmcGains, TsmcNdoGains, inertia
from .surface import cubic_coefficients, reference_trajectory


def _state(values) -> State:
    """Four floats from a sequence (a snapshot through JSON holds lists)."""
    x0, x1, x2, x3 = values
    return (float(x0), float(x1), float(x2), float(x3))


def _pair(values) -> tuple[float, float]:
    """Two floats from a sequence."""
    x0, x1 = values
    return (float(x0), float(x1))


#: Most RK4 substeps one communication step may take (a guard against a tiny ``max_substep``).
MAX_SUBSTEPS = 1_000_000


class PlantModel:
    """The true MWIP plant, eq. (4) of [1]_, advanced by RK4 substeps.

    Parameters
    ----------
    params : MwipParams
        True physical parameters (Table 2).
    initial_state : tuple of float
        ``(theta_w, omega_w, theta_b, omega_b)`` at the start time.
    disturbance : tuple of float
        ``(amplitude [N.m], omega [rad/s], phase [rad])`` of eq. (31).
    max_substep : float
        Largest internal RK4 substep [s].

    Notes
    -----
    A fall (``|theta_b|`` reaching ``pi/2``) is final: the state is frozen at
    the fall with ``theta_b = +-pi/2`` and zero velocities, ``fallen`` is set
    and ``t_fall`` records the time. See :func:`~.model.plant_advance`.
    """

    def __init__(
        self,
        params: MwipParams,
        initial_state: State,
        disturbance: tuple[float, float, float],
        max_substep: float,
    ) -> None:
        self.k = inertia(params)
        self.Dw = params.Dw
        self.Db = params.Db
        amplitude, omega, phase = disturbance
        self.disturbance = (float(amplitude), float(omega), float(phase))
        self.max_substep = max_substep
        self.state: State = _state(initial_state)
        self.t_fall: float | None = None

    @property
    def fallen(self) -> bool:
        """True once ``|theta_b|`` has reached ``pi/2``."""
        return self.t_fall is not None

    def outputs(self) -> tuple[float, float, float, float, float]:
        """What the plant FMU outputs: the state and the fall flag.

        Returns
        -------
        tuple of float
            ``(theta_w [rad], omega_w [rad/s], theta_b [rad], omega_b [rad/s], fallen [1])``, ``fallen`` 1.0
            once the body has fallen, else 0.0.
        """
        x0, x1, x2, x3 = self.state
        return (x0, x1, x2, x3, 0.0 if self.t_fall is None else 1.0)

    def snapshot(self) -> dict:
        """The evolving state, as JSON-serialisable data (FMU get/set state).

        Returns
        -------
        dict
            ``{"state": [...], "t_fall": float or None}``.
        """
        return {"state": list(self.state), "t_fall": self.t_fall}

    def restore(self, snapshot: dict) -> None:
        """Return to a :meth:`snapshot`.

        Parameters
        ----------
        snapshot : dict
            A value of :meth:`snapshot`, possibly through JSON.
        """
        self.state = _state(snapshot["state"])
        self.t_fall = None if snapshot["t_fall"] is None else float(snapshot["t_fall"])

    def step(self, t: float, h: float, u: float, tau_ext: float = 0.0) -> bool:
        """Advance from ``t`` to ``t + h`` with ``u`` and ``tau_ext`` held.

        Parameters
        ----------
        t : float
            Communication point [s].
        h : float
            Communication step [s], > 0.
        u : float
            Motor torque [N.m].
        tau_ext : float, optional
            Extra external torque added to eq. (31) [N.m].

        Returns
        -------
        bool
            True if the body fell during this step.

        Raises
        ------
        ValueError
            If the step needs more than :data:`MAX_SUBSTEPS` substeps.
        FloatingPointError
            If the state would not be finite at the end (absurd inputs); the
            state is left as it was.
        """
        if self.t_fall is not None:
            return False
        substeps = substep_count(h, self.max_substep)
        if substeps > MAX_SUBSTEPS:
            raise ValueError(
                f"a step of {h!r} s would take {substeps:.3g} RK4 substeps of at most {self.max_substep!r} s; "
                f"allowed at most {MAX_SUBSTEPS}: raise max_substep or shorten the step"
            )
        amplitude, omega, phase = self.disturbance
        state, t_fall = plant_advance(
            self.k, self.Dw, self.Db, t, self.state, h, u, (amplitude, omega, phase, tau_ext), self.max_substep
        )
        if not all(math.isfinite(x) for x in state):
            raise FloatingPointError(
                f"the state left the finite range over [{t!r}, {t + h!r}] s with u = {u!r} N.m, "
                f"tau_ext = {tau_ext!r} N.m; the step is refused and the state kept"
            )
        self.state, self.t_fall = state, t_fall
        return self.t_fall is not None


class SampledController:
    """What every controller of the MWIP shares: sampled inputs, cached outputs, the cubic latched at the start.

    At a communication point ``t_k`` the inputs ``(theta_w, omega_w, theta_b,
    omega_b)`` are the plant's samples; :meth:`outputs` returns
    ``(u, S, tau_d1_hat, tau_d2_hat, v)`` computed from them (direct
    feedthrough), and :meth:`step` moves to ``t_k + h``.

    The initial values (the cubic of eq. (33), the observer's ``z(0)``) follow
    the current inputs until :meth:`start` freezes them. The FMUs call it at
    ``fmi2ExitInitializationMode``, as FMI fixes initial values there: a
    master that passes the plant's initial outputs in Initialization Mode
    gets the paper's start, and one that does not gets the inputs' start
    values. Without an explicit call, the first :meth:`step` starts.

    Some masters write 0 to every input before initialization and the plant's
    outputs only later. When the inputs :meth:`start` froze were all zero,
    ``x(0)`` is taken again, once, from the first inputs not all zero that are
    set before the first :meth:`step` ends: at the first read of the outputs
    after they are set, so that the torque read then is the one the
    controller holds. A start frozen from any other inputs is kept (a master
    that feeds 0 to every input at its first step, as fmpy's SSP master does,
    or one that steps the plant first and hands ``x(t_1)`` to the first step).

    Parameters
    ----------
    Tf : float or None
        End time of the cubic [s]; None for a law without one.
    start_time : float
        Start time [s]; ``v`` is evaluated at ``t - start_time``.
    inputs : tuple of float
        Initial input values.
    """

    def __init__(self, Tf: float | None, start_time: float, inputs: State) -> None:
        self.Tf = Tf
        self.start_time = start_time
        self.t = start_time
        self.inputs = [float(x) for x in inputs]
        self.coefficients: tuple[float, float, float, float] | None = None
        self._outputs: tuple[float, float, float, float, float] | None = None
        #: The inputs :meth:`start` froze the initial values from.
        self.start_inputs: tuple[float, ...] | None = None

    def set_input(self, index: int, value: float) -> None:
        """Set input ``index`` (0 ``theta_w``, 1 ``omega_w``, 2 ``theta_b``, 3 ``omega_b``).

        Parameters
        ----------
        index : int
            Input position.
        value : float
            New value, in rad or rad/s.
        """
        self.inputs[index] = value
        self._outputs = None

    def set_inputs(self, positions: list[int], values: list[float]) -> None:
        """Set several inputs at once, as :meth:`set_input`.

        Parameters
        ----------
        positions : list of int
            Input positions, as ``index`` of :meth:`set_input`.
        values : list of float
            New values, in rad or rad/s.
        """
        inputs = self.inputs
        for index, value in zip(positions, values):
            inputs[index] = value
        self._outputs = None

    def outputs(self) -> tuple[float, float, float, float, float]:
        """Outputs at the current time from the current inputs.

        Returns
        -------
        tuple of float
            ``(u [N.m], S [rad/s], tau_d1_hat [N.m], tau_d2_hat [N.m], v [rad])``.
        """
        if self._outputs is None:
            if self.t == self.start_time and self._start_again():  # no call per step after the first
                # x(0) from these inputs: the master wrote zeros before initialization, the plant's state only now.
                self.coefficients = None
                self.start()
            self._outputs = self._evaluate()
        return self._outputs

    @property
    def started(self) -> bool:
        """True once the initial values are frozen, by :meth:`start` or the first :meth:`step`."""
        return self.coefficients is not None

    def start(self) -> None:
        """Freeze the initial values from the current inputs; later calls do nothing."""
        if self.coefficients is not None:
            return
        Tf = self.Tf
        self.coefficients = (
            (0.0, 0.0, 0.0, 0.0) if Tf is None else cubic_coefficients(self.inputs[2], self.inputs[3], Tf)
        )
        self.start_inputs = tuple(self.inputs)
        self._on_start()
        self._outputs = None

    def _start_again(self) -> bool:
        """Before the first step ends: the start was frozen from zeros, and the inputs are not all zero now."""
        return (
            self.t == self.start_time
            and self.start_inputs is not None
            and not any(self.start_inputs)
            and any(self.inputs)
        )

    def reference(self) -> tuple[float, float, float]:
        """``(v, v', v'')`` of eq. (32) now: the latched cubic, or before the first step the inputs' one.

        Returns
        -------
        tuple of float
            The augmenting function and its derivatives.
        """
        Tf = self.Tf
        if Tf is None:
            return (0.0, 0.0, 0.0)  # a law without the cubic: v = 0
        coefficients = self.coefficients or cubic_coefficients(self.inputs[2], self.inputs[3], Tf)
        return reference_trajectory(self.t - self.start_time, coefficients, Tf)

    def step(self, t: float, h: float) -> None:
        """Move from the communication point ``t`` to ``t + h``.

        Parameters
        ----------
        t : float
            Current communication point [s].
        h : float
            Communication step [s], > 0.
        """
        self.start()
        u = self.outputs()[0]
        self._advance(u, h)
        self.t = t + h
        self._outputs = None

    def snapshot(self) -> dict:
        """The evolving state, as JSON-serialisable data (FMU get/set state).

        Returns
        -------
        dict
            Time, inputs, the latched cubic and a subclass's own state.
        """
        return {
            "t": self.t,
            "inputs": list(self.inputs),
            "coefficients": None if self.coefficients is None else list(self.coefficients),
            "start_inputs": None if self.start_inputs is None else list(self.start_inputs),
            **self._own_snapshot(),
        }

    def restore(self, snapshot: dict) -> None:
        """Return to a :meth:`snapshot`.

        Parameters
        ----------
        snapshot : dict
            A value of :meth:`snapshot`, possibly through JSON.
        """
        self.t = float(snapshot["t"])
        self.inputs = [float(x) for x in snapshot["inputs"]]
        c = snapshot["coefficients"]
        self.coefficients = None if c is None else _state(c)
        x0 = snapshot.get("start_inputs")
        self.start_inputs = None if x0 is None else tuple(float(x) for x in x0)
        self._restore_own(snapshot)
        self._outputs = None

    def _own_snapshot(self) -> dict:
        return {}

    def _restore_own(self, snapshot: dict) -> None:
        pass

    def _evaluate(self) -> tuple[float, float, float, float, float]:
        raise NotImplementedError

    def _advance(self, u: float, h: float) -> None:
        """Update the internal state over the step; ``u`` is the torque held over it."""

    def _on_start(self) -> None:
        """Freeze a subclass's own initial values (called once by :meth:`start`)."""


class TsmcNdoController(SampledController):
    """The TSMC-NDO of [1]_ as a sampled-data controller with direct feedthrough.

    At a communication point ``t_k`` the inputs ``(theta_w, omega_w, theta_b,
    omega_b)`` are the plant's samples; :meth:`outputs` returns the torque
    for ``[t_k, t_k + h)`` computed from them, with eqs. (13), (23), (25),
    (32) and (34). :meth:`step` then moves to ``t_k + h``.

    The observer state ``z`` of eq. (16) is integrated over each step by the
    trapezoidal rule, :func:`~.observer.observer_trapezoid_step`, a
    predictor-corrector on the samples that bound the step. :meth:`step`
    saves ``z(t_k)``, the sample at ``t_k`` and the torque held over the
    step; until the next sample arrives, the end of the step is predicted
    with the held sample. When the inputs of ``t_k+1`` are set, ``z(t_k+1)``
    is recomputed from the saved ``z(t_k)`` with them, so the correction is
    made exactly once per step, however often the outputs are read and
    however often the inputs are set again.

    Until :meth:`start` (or the first :meth:`step`), the cubic of eq. (33)
    and the initial observer state (``tau_d_hat(0) = 0``) follow the current
    inputs; :meth:`start` freezes both.

    Parameters
    ----------
    nominal : MwipParams
        Nominal model known to the controller (Table 2, nominal body).
    gains : TsmcNdoGains
        Design parameters (Table 3).
    start_time : float, optional
        Start time [s]; ``v`` is evaluated at ``t - start_time``.
    inputs : tuple of float, optional
        Initial input values.
    """

    def __init__(
        self,
        nominal: MwipParams,
        gains: TsmcNdoGains,
        start_time: float = 0.0,
        inputs: State = (0.0, 0.0, 0.0, 0.0),
    ) -> None:
        super().__init__(gains.Tf, start_time, inputs)
        self.k_hat = inertia(nominal)
        self.gains = gains
        self.X = gains.X
        self.z: tuple[float, float] = (0.0, 0.0)
        self.last_step: tuple[tuple[float, float, float], float, tuple[float, float], float] | None = None
        self._z_now: tuple[float, float] = (0.0, 0.0)

    def _evaluate(self) -> tuple[float, float, float, float, float]:
        _, omega_w, theta_b, omega_b = self.inputs
        g = self.gains
        if not self.started:
            z = initial_observer_state(self.X, omega_w, omega_b)
        elif self.last_step is None:
            z = self.z  # frozen by start()
        else:
            sample0, u0, z0, h = self.last_step
            z = observer_trapezoid_step(self.k_hat, self.X, sample0, (theta_b, omega_w, omega_b), u0, z0, h)
        self._z_now = z
        reference = self.reference()
        tau_hat = disturbance_estimate(self.X, z, omega_w, omega_b)
        u, S = tsmc_ndo_torque(self.k_hat, theta_b, omega_b, reference, tau_hat, g.c, g.gamma, g.d1, g.d2, g.phi)
        return (u, S, tau_hat[0], tau_hat[1], reference[0])

    def _own_snapshot(self) -> dict:
        last = None
        if self.last_step is not None:
            sample0, u0, z0, h = self.last_step
            last = [list(sample0), u0, list(z0), h]
        return {"z": list(self.z), "last_step": last}

    def _restore_own(self, snapshot: dict) -> None:
        self.z = _pair(snapshot["z"])
        last = snapshot["last_step"]
        if last is None:
            self.last_step = None
        else:
            sample0, u0, z0, h = last
            theta_b, omega_w, omega_b = sample0
            self.last_step = ((float(theta_b), float(omega_w), float(omega_b)), float(u0), _pair(z0), float(h))

    def _on_start(self) -> None:
        self.z = initial_observer_state(self.X, self.inputs[1], self.inputs[3])

    def _advance(self, u: float, h: float) -> None:
        self.z = self._z_now
        _, omega_w, theta_b, omega_b = self.inputs
        self.last_step = ((theta_b, omega_w, omega_b), u, self.z, h)


class TsmcController(SampledController):
    """The TSMC baseline of ref. [14] of [1]_ (reconstructed, :func:`~.control.tsmc_torque`), without observer.

    Same interface as :class:`TsmcNdoController`; ``tau_d1_hat = tau_d2_hat = 0``.

    Parameters
    ----------
    nominal : MwipParams
        Nominal model known to the controller.
    gains : TsmcGains
        Design parameters.
    start_time : float, optional
        Start time [s].
    inputs : tuple of float, optional
        Initial input values.
    """

    def __init__(
        self, nominal: MwipParams, gains: TsmcGains, start_time: float = 0.0, inputs: State = (0.0, 0.0, 0.0, 0.0)
    ) -> None:
        super().__init__(gains.Tf, start_time, inputs)
        self.k_hat = inertia(nominal)
        self.gains = gains

    def _evaluate(self) -> tuple[float, float, float, float, float]:
        g = self.gains
        reference = self.reference()
        u, S = tsmc_torque(self.k_hat, self.inputs[2], self.inputs[3], reference, g.c, g.F_ratio, g.D, g.Gamma, g.phi)
        return (u, S, 0.0, 0.0, reference[0])


class LqrController(SampledController):
    """The LQR baseline of Section 4 of [1]_ (:func:`~.control.lqr_torque`): no surface, no observer, no cubic.

    Same interface as :class:`TsmcNdoController`; ``S``, ``tau_d1_hat``,
    ``tau_d2_hat`` and ``v`` are 0.

    Parameters
    ----------
    gains : LqrGains
        ``K1, K2, K3``.
    start_time : float, optional
        Start time [s].
    inputs : tuple of float, optional
        Initial input values.
    """

    def __init__(self, gains: LqrGains, start_time: float = 0.0, inputs: State = (0.0, 0.0, 0.0, 0.0)) -> None:
        super().__init__(None, start_time, inputs)
        self.K = (gains.K1, gains.K2, gains.K3)

    def _evaluate(self) -> tuple[float, float, float, float, float]:
        return (lqr_torque(self.K, self.inputs[1], self.inputs[2], self.inputs[3]), 0.0, 0.0, 0.0, 0.0)
