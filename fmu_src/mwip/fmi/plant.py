"""``MwipPlant.fmu``: the true MWIP plant, eq. (4) of Ri et al. (2014), as an FMI 2.0 co-simulation FMU."""

from __future__ import annotations

from ..core.components import PlantModel
from ..core.params import PAPER_DISTURBANCE, PAPER_INITIAL_STATE, STATE, TRUE, MwipParams
from .pythonfmu_api import Fmi2Status, Fmi2Variability
from .slave import MwipSlave
from .variables import STATE_UNITS

_INITIAL = tuple(f"{name}0" for name in STATE)
_DISTURBANCE = ("tau_ex_amplitude", "tau_ex_omega", "tau_ex_phase")


class MwipPlant(MwipSlave):
    """The true plant of Table 2, with the disturbance (31), integrated by RK4 substeps.

    The motor torque ``u`` and the extra torque ``tau_ext`` are held over each
    communication step. A fall (``|theta_b|`` reaching pi/2) freezes the state
    at the fall, sets ``fallen`` to 1 and logs a warning once.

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

    parameter_groups = (
        (
            TRUE,
            {
                "mw": "Wheel mass mw, Table 2 [kg]",
                "Iw": "Wheel moment of inertia Iw, Table 2 [kg.m2]",
                "r": "Wheel radius r, Table 2 [m]",
                "mb": "Body mass mb (true value), Table 2 [kg]",
                "Ib": "Body moment of inertia Ib (true value), Table 2 [kg.m2]",
                "l": "Axle to body centre of gravity l (true value), Table 2 [m]",
                "Db": "Viscous resistance of the driving system Db, eq. (5), Table 2 [N.m.s/rad]",
                "Dw": "Viscous resistance of the ground Dw, eq. (5), Table 2 [N.m.s/rad]",
                "g": "Gravitational acceleration g in Gb = mb g l, eq. (3) [m/s2]",
            },
        ),
        (
            {
                **dict(zip(_INITIAL, PAPER_INITIAL_STATE)),
                **dict(zip(_DISTURBANCE, PAPER_DISTURBANCE)),
                "max_substep": 1e-3,
            },
            {
                **{
                    f"{name}0": f"Initial {name}, Section 4 (theta_b(0) = -10 deg) [{unit}]"
                    for name, unit in zip(STATE, STATE_UNITS)
                },
                "tau_ex_amplitude": "Amplitude of tau_ex = A sin(w t + p), eq. (31) [N.m]",
                "tau_ex_omega": "Angular frequency w of tau_ex, eq. (31) [rad/s]",
                "tau_ex_phase": "Phase p of tau_ex, eq. (31) [rad]",
                "max_substep": (
                    "Largest RK4 substep integrating eq. (4); a step h uses ceil(h/max_substep) equal substeps [s]"
                ),
            },
        ),
    )

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._fall_logged = False
        self.input("u", "Wheel motor torque u, tau = (u, 0), eq. (4) [N.m]", 0.0)
        self.input("tau_ext", "Extra external torque added to tau_ex of eq. (31) (default 0) [N.m]", 0.0)
        descriptions = (
            "Wheel rotation angle theta_w, q1 of eq. (4)",
            "Wheel angular velocity d(theta_w)/dt, eq. (4)",
            "Body inclination angle theta_b, q2 of eq. (4); +-pi/2 once fallen",
            "Body angular velocity d(theta_b)/dt, eq. (4)",
        )
        # The order of PlantModel.outputs().
        for name, unit, text in zip(STATE, STATE_UNITS, descriptions):
            self.output(name, f"{text} [{unit}]", depends_on=())
        # A Real 0/1, not a Boolean: a master that reads every output with fmi2GetReal reads it too.
        self.output(
            "fallen",
            "1 once |theta_b| of eq. (4) has reached pi/2, else 0; the state is then frozen (a Real flag, so that "
            "masters reading every output with fmi2GetReal read it) [1]",
            depends_on=(),
            variability=Fmi2Variability.discrete,
        )

    def adapter_state(self) -> dict:
        """The held torques and whether the fall has been logged.

        Returns
        -------
        dict
            JSON-serialisable values.
        """
        u, tau_ext = self._inputs
        return {"u": u, "tau_ext": tau_ext, "fall_logged": self._fall_logged}

    def restore_adapter_state(self, state: dict) -> None:
        """Restore what :meth:`adapter_state` returned.

        Parameters
        ----------
        state : dict
            A value of :meth:`adapter_state`.
        """
        self._inputs = [float(state["u"]), float(state["tau_ext"])]
        self._fall_logged = bool(state["fall_logged"])

    def build_core(self) -> PlantModel:
        """Build the plant from the current parameters."""
        p = self.params
        state = tuple(p[name] for name in _INITIAL)
        disturbance = tuple(p[name] for name in _DISTURBANCE)
        return PlantModel(self.from_params(MwipParams), state, disturbance, p["max_substep"])

    def step(self, current_time: float, step_size: float) -> bool:
        """Advance the plant with ``u`` and ``tau_ext`` held."""
        plant = self.core
        u, tau_ext = self._inputs
        try:
            fell = plant.step(current_time, step_size, u, tau_ext)
        except (ValueError, FloatingPointError) as exc:
            self.log(f"doStep(t={current_time!r}, h={step_size!r}) refused: {exc}", Fmi2Status.error)
            return False
        if fell and not self._fall_logged:
            self._fall_logged = True
            self.log(
                f"the body has fallen: theta_b reached {plant.state[2]:+.6f} rad at t = {plant.t_fall:.6f} s; "
                "the state is frozen from then on (theta_b = +-pi/2, zero velocities, fallen = 1)",
                Fmi2Status.warning,
            )
        return True
