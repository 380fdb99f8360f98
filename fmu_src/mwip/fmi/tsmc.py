"""``TsmcController.fmu``: the TSMC baseline of ref. [14] of Ri et al. (2014), reconstructed, as an FMI 2.0 FMU."""

from __future__ import annotations

from ..core.components import TsmcController as TsmcCore
from ..core.params import NOMINAL, TSMC_GAINS, TsmcGains
from .controller import NOMINAL_DESCRIPTIONS, ControllerSlave


class TsmcController(ControllerSlave):
    """The TSMC of Park and Tsuji (ref. [14] of the paper) on the surface (23) and the cubic (32): a reconstruction.

    Section 4 of the paper gives the parameters (F = 0.7 F^, C = 3, Gamma = 3, D = 0.3, phi = 0.05) but not the
    law; this FMU implements the reconstruction of docs/equations.md, see :func:`mwip.core.control.tsmc_torque`.
    Drop-in replacement for ``TsmcNdoController.fmu``: same inputs and outputs; no observer, so
    ``tau_d1_hat = tau_d2_hat = 0``.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave` by the FMU runtime.
    """

    description = (
        "TSMC baseline (ref. [14] of Ri et al., Math. Probl. Eng. 2014, 284216; Park and Tsuji 1999), "
        "RECONSTRUCTED: the paper gives its parameters, not its law. Surface (23), cubic (32)-(33), sat (34), "
        "nominal model of Table 2, no disturbance observer."
    )

    max_stable_step = 0.0656

    parameter_groups = (
        (NOMINAL, NOMINAL_DESCRIPTIONS),
        (
            TSMC_GAINS,
            {
                "F_ratio": "F = F_ratio |f^|: bound on the error of f in theta_b'' = f + b u + d, eq. (20) [1]",
                "Gamma": "Reaching gain Gamma of K = F + D + Gamma, Section 4 (ref. [14]) [rad/s2]",
                "D": "Bound D on the disturbance d of eq. (20), Section 4 (ref. [14]) [rad/s2]",
                "c": "Slope c of the surface S = omega_b + c theta_b - v' - c v, eq. (23), Section 4 [1/s]",
                "phi": "Boundary-layer width phi of sat(S/phi), eq. (34), Section 4 [rad/s]",
                "Tf": "End time Tf of the augmenting cubic v(t), eq. (32); 0: no augmenting function, v = 0 [s]",
            },
        ),
    )

    law = "TSMC"
    input_texts = (
        "Wheel rotation angle theta_w, eq. (4) (unused by the law: uniform controller interface)",
        "Wheel angular velocity d(theta_w)/dt, eq. (4) (unused by the law: uniform controller interface)",
        "Body inclination theta_b, eqs. (20), (23)",
        "Body angular velocity d(theta_b)/dt, eqs. (20), (23)",
    )
    output_texts = (
        "Wheel motor torque u of the reconstructed TSMC law with sat, eq. (34), held over [t_k, t_k+h)",
        "Sliding variable S, eq. (23)",
        None,
        None,
        "Augmenting function v(t), eq. (32)",
    )
    # The law uses theta_b and omega_b only.
    feedthrough = ("theta_b", "omega_b")

    def build_core(self) -> TsmcCore:
        """Build the TSMC from the nominal model, the gains and the inputs held."""
        return TsmcCore(self.nominal(), self.from_params(TsmcGains), **self.sampling())
