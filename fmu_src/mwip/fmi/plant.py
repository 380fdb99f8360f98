"""``MwipPlant.fmu``: the true MWIP plant, eq. (4) of Ri et al. (2014), as an FMI 2.0 co-simulation FMU."""

from __future__ import annotations

from pythonfmu.enums import Fmi2Status

from ..core.components import PlantModel
from ..core.params import PAPER_DISTURBANCE, PAPER_INITIAL_STATE, TRUE, MwipParams
from .slave import MwipSlave

_STATE = ("theta_w", "omega_w", "theta_b", "omega_b")


class MwipPlant(MwipSlave):
    """The true plant of Table 2, with the disturbance (31), integrated by RK4 substeps.

    The motor torque ``u`` and the extra torque ``tau_ext`` are held over each
    communication step. A fall (``|theta_b|`` reaching pi/2) freezes the state
    at the fall, sets ``fallen`` and logs a warning once.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime
        (``instance_name``, ``resources``, ``visible``).
    """

    description = (
        "Mobile wheeled inverted pendulum, eq. (4) of Ri et al., Math. Probl. Eng. 2014, 284216, "
        "with the true parameters of Table 2 and the external torque of eq. (31); RK4 substeps."
    )

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.u = 0.0
        self.tau_ext = 0.0
        self._fall_logged = False
        docs = {
            "mw": ("kg", "Wheel mass mw, Table 2"),
            "Iw": ("kg.m2", "Wheel moment of inertia Iw, Table 2"),
            "r": ("m", "Wheel radius r, Table 2"),
            "mb": ("kg", "Body mass mb (true value), Table 2"),
            "Ib": ("kg.m2", "Body moment of inertia Ib (true value), Table 2"),
            "l": ("m", "Axle to body centre of gravity l (true value), Table 2"),
            "Db": ("N.m.s/rad", "Viscous resistance of the driving system Db, eq. (5), Table 2"),
            "Dw": ("N.m.s/rad", "Viscous resistance of the ground Dw, eq. (5), Table 2"),
            "g": ("m/s2", "Gravitational acceleration g in Gb = mb g l, eq. (3)"),
        }
        for name, (unit, text) in docs.items():
            self.parameter(name, getattr(TRUE, name), unit, text)
        for name, value, unit in zip(_STATE, PAPER_INITIAL_STATE, ("rad", "rad/s", "rad", "rad/s")):
            self.parameter(f"{name}0", value, unit, f"Initial {name}, Section 4 (theta_b(0) = -10 deg)")
        amplitude, omega, phase = PAPER_DISTURBANCE
        self.parameter("tau_ex_amplitude", amplitude, "N.m", "Amplitude of tau_ex = A sin(w t + p), eq. (31)")
        self.parameter("tau_ex_omega", omega, "rad/s", "Angular frequency w of tau_ex, eq. (31)")
        self.parameter("tau_ex_phase", phase, "rad", "Phase p of tau_ex, eq. (31)")
        self.parameter(
            "max_substep",
            1e-3,
            "s",
            "Largest RK4 substep integrating eq. (4); a step h uses ceil(h/max_substep) equal substeps",
        )
        self.input("u", "N.m", "Wheel motor torque u, tau = (u, 0), eq. (4)", lambda: self.u, self._set_u)
        self.input(
            "tau_ext",
            "N.m",
            "Extra external torque added to tau_ex of eq. (31) (default 0)",
            lambda: self.tau_ext,
            self._set_tau_ext,
        )
        descriptions = (
            "Wheel rotation angle theta_w, q1 of eq. (4)",
            "Wheel angular velocity d(theta_w)/dt, eq. (4)",
            "Body inclination angle theta_b, q2 of eq. (4); +-pi/2 once fallen",
            "Body angular velocity d(theta_b)/dt, eq. (4)",
        )
        for i, (name, unit, text) in enumerate(zip(_STATE, ("rad", "rad/s", "rad", "rad/s"), descriptions)):
            self.output(name, unit, text, (lambda i=i: self.core.state[i]), depends_on=())
        self.output(
            "fallen",
            None,
            "True once |theta_b| of eq. (4) has reached pi/2; the state is then frozen (boolean, no unit)",
            lambda: self.core.fallen,
            depends_on=(),
        )

    def _set_u(self, value: float) -> None:
        self.u = value

    def _set_tau_ext(self, value: float) -> None:
        self.tau_ext = value

    def adapter_state(self) -> dict:
        """The held torques and whether the fall has been logged.

        Returns
        -------
        dict
            JSON-serialisable values.
        """
        return {"u": self.u, "tau_ext": self.tau_ext, "fall_logged": self._fall_logged}

    def restore_adapter_state(self, state: dict) -> None:
        """Restore what :meth:`adapter_state` returned.

        Parameters
        ----------
        state : dict
            A value of :meth:`adapter_state`.
        """
        self.u = float(state["u"])
        self.tau_ext = float(state["tau_ext"])
        self._fall_logged = bool(state["fall_logged"])

    def build_core(self) -> PlantModel:
        """Build the plant from the current parameters."""
        p = self.params
        params = MwipParams(**{name: p[name] for name in MwipParams.__dataclass_fields__})
        state = tuple(p[f"{name}0"] for name in _STATE)
        disturbance = (p["tau_ex_amplitude"], p["tau_ex_omega"], p["tau_ex_phase"])
        return PlantModel(params, state, disturbance, p["max_substep"])

    def step(self, current_time: float, step_size: float) -> bool:
        """Advance the plant with ``u`` and ``tau_ext`` held."""
        plant = self.core
        try:
            fell = plant.step(current_time, step_size, self.u, self.tau_ext)
        except (ValueError, FloatingPointError) as exc:
            self.log(f"doStep(t={current_time!r}, h={step_size!r}) refused: {exc}", Fmi2Status.error)
            return False
        if fell and not self._fall_logged:
            self._fall_logged = True
            self.log(
                f"the body has fallen: theta_b reached {plant.state[2]:+.6f} rad at t = {plant.t_fall:.6f} s; "
                "the state is frozen from then on (theta_b = +-pi/2, zero velocities, fallen = true)",
                Fmi2Status.warning,
            )
        return True
