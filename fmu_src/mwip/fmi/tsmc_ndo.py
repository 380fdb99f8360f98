"""``TsmcNdoController.fmu``: the TSMC-NDO of Ri et al. (2014) as an FMI 2.0 co-simulation FMU."""

from __future__ import annotations

from ..core.components import TsmcNdoController as TsmcNdoCore
from ..core.params import NOMINAL, TSMC_NDO_GAINS, TsmcNdoGains
from .controller import NOMINAL_DESCRIPTIONS, ControllerSlave


class TsmcNdoController(ControllerSlave):
    """Terminal sliding mode control with the nonlinear disturbance observer, eqs. (13)-(34).

    ``u`` has direct feedthrough: once the inputs at ``t_k`` are set, ``u`` is
    the torque for ``[t_k, t_k + h)`` computed from them. The observer state
    is integrated over each step by the trapezoidal rule, using the samples
    at both ends of the step (see :class:`mwip.core.components.TsmcNdoController`).

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime
        (``instance_name``, ``resources``, ``visible``).
    """

    description = (
        "TSMC-NDO balance controller of Ri et al., Math. Probl. Eng. 2014, 284216: law (25)-(26) with "
        "sat (34), surface (23), cubic (32)-(33) and disturbance observer (13)-(18), nominal model of Table 2."
    )

    max_stable_step = 0.0769

    parameter_groups = (
        (NOMINAL, NOMINAL_DESCRIPTIONS),
        (
            TSMC_NDO_GAINS,
            {
                "gamma": "Reaching gain gamma > 0 of k = gamma + m11 d2 + D2 d1, eq. (26), Table 3 [kg2.m4/s2]",
                "c": "Slope c of the surface S = omega_b + c theta_b - v' - c v, eq. (23), Table 3 [1/s]",
                "d1": "Bound d1 >= |tau_d1 - tau_d1_hat|, Assumption 1, eq. (24), Table 3 [N.m]",
                "d2": "Bound d2 >= |tau_d2 - tau_d2_hat|, Assumption 1, eq. (24), Table 3 [N.m]",
                "c1": "Observer gain X[0][0], eq. (15), Table 3 [N.m.s/rad]",
                "c2": "Observer gain X[0][1], eq. (15), Table 3 [N.m.s/rad]",
                "c3": "Observer gain X[1][0], eq. (15), Table 3 [N.m.s/rad]",
                "c4": "Observer gain X[1][1], eq. (15), Table 3 [N.m.s/rad]",
                "phi": "Boundary-layer width phi of sat(S/phi), eq. (34), Table 3 [rad/s]",
                "Tf": (
                    "End time Tf of the augmenting cubic v(t), eq. (32), Table 3; 0: no augmenting function, v = 0 [s]"
                ),
            },
        ),
    )

    law = "TSMC-NDO"
    input_texts = (
        "Wheel rotation angle theta_w, eq. (4) (unused by the law (25): uniform controller interface)",
        "Wheel angular velocity d(theta_w)/dt, in tau_d_hat = z + X dq/dt, eq. (13)",
        "Body inclination theta_b, eqs. (23), (25)",
        "Body angular velocity d(theta_b)/dt, eqs. (13), (23), (25)",
    )
    output_texts = (
        "Wheel motor torque u of eq. (25) with sat (34), held over [t_k, t_k+h)",
        "Sliding variable S, eq. (23)",
        "Disturbance estimate tau_d_hat[0] = z1 + (X dq/dt)[0], eq. (13)",
        "Disturbance estimate tau_d_hat[1] = z2 + (X dq/dt)[1], eq. (13)",
        "Augmenting function v(t), eq. (32)",
    )
    # The law uses no wheel angle; every output depends on these inputs at the same instant.
    feedthrough = ("omega_w", "theta_b", "omega_b")

    def build_core(self) -> TsmcNdoCore:
        """Build the TSMC-NDO from the nominal model, the gains and the inputs held."""
        return TsmcNdoCore(self.nominal(), self.from_params(TsmcNdoGains), **self.sampling())
