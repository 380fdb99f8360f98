"""``LqrController.fmu``: the LQR baseline of Section 4 of Ri et al. (2014) as an FMI 2.0 FMU."""

from __future__ import annotations

from ..core.components import LqrController as LqrCore
from ..core.params import LQR_GAINS, LqrGains
from .controller import ControllerSlave

_FEEDTHROUGH = ("omega_w", "theta_b", "omega_b")


class LqrController(ControllerSlave):
    """``u = -(K1 omega_w + K2 theta_b + K3 omega_b)`` with the paper's ``K = [-43.141, -962.2, -255.2]``.

    Drop-in replacement for ``TsmcNdoController.fmu``: same inputs and outputs; ``S``, ``tau_d1_hat``,
    ``tau_d2_hat`` and ``v`` are 0. ``mwip_cosim.studies.lqr`` computes other gains from the linearised
    nominal model with python-control.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime.
    """

    description = (
        "LQR baseline of Ri et al., Math. Probl. Eng. 2014, 284216, Section 4: u = -K [omega_w, theta_b, omega_b], "
        "K = [-43.141, -962.2, -255.2] (decimal points restored from the OCR, see EQUATIONS.md)."
    )

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        docs = {
            "K1": ("N.m.s/rad", "LQR gain on omega_w, u = -K x, Section 4 (Fig. 5: u(0) = -168 N.m)"),
            "K2": ("N.m/rad", "LQR gain on theta_b, u = -K x, Section 4"),
            "K3": ("N.m.s/rad", "LQR gain on omega_b, u = -K x, Section 4"),
        }
        for name, (unit, text) in docs.items():
            self.parameter(name, getattr(LQR_GAINS, name), unit, text)
        self.declare_io(
            (
                "Wheel rotation angle theta_w, eq. (4) (unused by the law: uniform controller interface)",
                "Wheel angular velocity d(theta_w)/dt, state x[0] of the LQR, Section 4",
                "Body inclination theta_b, state x[1] of the LQR, Section 4",
                "Body angular velocity d(theta_b)/dt, state x[2] of the LQR, Section 4",
            ),
            (
                "Wheel motor torque u = -K x of the LQR, Section 4, held over [t_k, t_k+h)",
                "Always 0: the LQR has no sliding surface, eq. (23) (uniform controller interface)",
                "Always 0: the LQR has no disturbance observer, eq. (13) (uniform controller interface)",
                "Always 0: the LQR has no disturbance observer, eq. (13) (uniform controller interface)",
                "Always 0: the LQR has no augmenting function, eq. (32) (uniform controller interface)",
            ),
            _FEEDTHROUGH,
        )

    def build_core(self) -> LqrCore:
        """Build the controller from the current parameters and inputs."""
        gains = LqrGains(**{name: self.params[name] for name in LqrGains.__dataclass_fields__})
        return LqrCore(gains, start_time=self.start_time, inputs=tuple(self._inputs))
