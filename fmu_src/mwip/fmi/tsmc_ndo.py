"""``TsmcNdoController.fmu``: the TSMC-NDO of Ri et al. (2014) as an FMI 2.0 co-simulation FMU."""

from __future__ import annotations

from ..core.components import TsmcNdoController as TsmcNdoCore
from ..core.params import TSMC_NDO_GAINS, TsmcNdoGains
from .controller import ControllerSlave

#: The law uses no wheel angle; every output depends on these inputs at the same instant.
_FEEDTHROUGH = ("omega_w", "theta_b", "omega_b")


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

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.declare_nominal()
        gain_docs = {
            "gamma": ("kg2.m4/s2", "Reaching gain gamma > 0 of k = gamma + m11 d2 + D2 d1, eq. (26), Table 3"),
            "c": ("1/s", "Slope c of the surface S = omega_b + c theta_b - v' - c v, eq. (23), Table 3"),
            "d1": ("N.m", "Bound d1 >= |tau_d1 - tau_d1_hat|, Assumption 1, eq. (24), Table 3"),
            "d2": ("N.m", "Bound d2 >= |tau_d2 - tau_d2_hat|, Assumption 1, eq. (24), Table 3"),
            "c1": ("N.m.s/rad", "Observer gain X[0][0], eq. (15), Table 3"),
            "c2": ("N.m.s/rad", "Observer gain X[0][1], eq. (15), Table 3"),
            "c3": ("N.m.s/rad", "Observer gain X[1][0], eq. (15), Table 3"),
            "c4": ("N.m.s/rad", "Observer gain X[1][1], eq. (15), Table 3"),
            "phi": ("rad/s", "Boundary-layer width phi of sat(S/phi), eq. (34), Table 3"),
            "Tf": ("s", "End time Tf of the augmenting cubic v(t), eq. (32), Table 3"),
        }
        for name, (unit, text) in gain_docs.items():
            self.parameter(name, getattr(TSMC_NDO_GAINS, name), unit, text)
        self.declare_io(
            (
                "Wheel rotation angle theta_w, eq. (4) (unused by the law (25): uniform controller interface)",
                "Wheel angular velocity d(theta_w)/dt, in tau_d_hat = z + X dq/dt, eq. (13)",
                "Body inclination theta_b, eqs. (23), (25)",
                "Body angular velocity d(theta_b)/dt, eqs. (13), (23), (25)",
            ),
            (
                "Wheel motor torque u of eq. (25) with sat (34), held over [t_k, t_k+h)",
                "Sliding variable S, eq. (23)",
                "Disturbance estimate tau_d_hat[0] = z1 + (X dq/dt)[0], eq. (13)",
                "Disturbance estimate tau_d_hat[1] = z2 + (X dq/dt)[1], eq. (13)",
                "Augmenting function v(t), eq. (32)",
            ),
            _FEEDTHROUGH,
        )

    def build_core(self) -> TsmcNdoCore:
        """Build the controller from the current parameters and inputs."""
        p = self.params
        gains = TsmcNdoGains(**{name: p[name] for name in TsmcNdoGains.__dataclass_fields__})
        return TsmcNdoCore(self.nominal(), gains, start_time=self.start_time, inputs=tuple(self._inputs))
