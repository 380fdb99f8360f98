"""``LqrController.fmu``: the LQR baseline of Section 4 of Ri et al. (2014) as an FMI 2.0 FMU."""

from __future__ import annotations

from ..core.components import LqrController as LqrCore
from ..core.params import LQR_GAINS, LqrGains
from .controller import ControllerSlave


class LqrController(ControllerSlave):
    """``u = -(K1 omega_w + K2 theta_b + K3 omega_b)`` with the paper's K (:data:`mwip.core.params.LQR_GAINS`).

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
        f"K = [{LQR_GAINS.K1:g}, {LQR_GAINS.K2:g}, {LQR_GAINS.K3:g}] "
        "(decimal points restored from the OCR, see docs/equations.md)."
    )

    parameter_groups = (
        (
            LQR_GAINS,
            {
                "K1": "LQR gain on omega_w, u = -K x, Section 4 (Fig. 5: u(0) = -168 N.m) [N.m.s/rad]",
                "K2": "LQR gain on theta_b, u = -K x, Section 4 [N.m/rad]",
                "K3": "LQR gain on omega_b, u = -K x, Section 4 [N.m.s/rad]",
            },
        ),
    )

    law = "LQR"
    input_texts = (
        "Wheel rotation angle theta_w, eq. (4) (unused by the law: uniform controller interface)",
        "Wheel angular velocity d(theta_w)/dt, state x[0] of the LQR, Section 4",
        "Body inclination theta_b, state x[1] of the LQR, Section 4",
        "Body angular velocity d(theta_b)/dt, state x[2] of the LQR, Section 4",
    )
    output_texts = (
        "Wheel motor torque u = -K x of the LQR, Section 4, held over [t_k, t_k+h)",
        None,
        None,
        None,
        None,
    )
    feedthrough = ("omega_w", "theta_b", "omega_b")

    def build_core(self) -> LqrCore:
        """Build the LQR from the gains and the inputs held."""
        return LqrCore(self.from_params(LqrGains), **self.sampling())
