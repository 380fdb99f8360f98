"""The paper's equations in plain Python, with ``math`` only.

Nothing here imports numpy, fmpy or pythonfmu: the FMUs run this code, and
so do the master's reference simulator and the verification suite.

References
----------
.. [1] S. Ri, J. Huang, Y. Wang, M. Kim, S. An, "Terminal Sliding Mode
   Control of Mobile Wheeled Inverted Pendulum System with Nonlinear
   Disturbance Observer", Math. Probl. Eng. 2014, Article ID 284216.
"""

from .control import lqr_torque, nominal_body_dynamics, switching_gain, tsmc_ndo_torque, tsmc_torque
from .model import (
    FALL_ANGLE,
    accelerations,
    det_mass_matrix,
    external_torque,
    mass_matrix,
    nonlinear_terms,
    plant_advance,
    plant_derivatives,
    rk4_step,
    viscous_friction,
)
from .observer import (
    disturbance_estimate,
    initial_observer_state,
    inverse_mass_matrix,
    lumped_disturbance,
    observer_gain,
    observer_rhs,
    observer_trapezoid_step,
)
from .params import (
    LQR_GAINS,
    NOMINAL,
    PAPER_DISTURBANCE,
    PAPER_INITIAL_STATE,
    TRUE,
    TSMC_GAINS,
    TSMC_NDO_GAINS,
    Inertia,
    LqrGains,
    MwipParams,
    TsmcGains,
    TsmcNdoGains,
    inertia,
)
from .surface import cubic_coefficients, reference_trajectory, sat, sliding_surface, switching

__all__ = [
    "LQR_GAINS",
    "TSMC_GAINS",
    "LqrGains",
    "TsmcGains",
    "lqr_torque",
    "tsmc_torque",
    "FALL_ANGLE",
    "NOMINAL",
    "PAPER_DISTURBANCE",
    "PAPER_INITIAL_STATE",
    "TRUE",
    "TSMC_NDO_GAINS",
    "Inertia",
    "MwipParams",
    "TsmcNdoGains",
    "accelerations",
    "cubic_coefficients",
    "det_mass_matrix",
    "disturbance_estimate",
    "external_torque",
    "inertia",
    "initial_observer_state",
    "inverse_mass_matrix",
    "lumped_disturbance",
    "mass_matrix",
    "nominal_body_dynamics",
    "nonlinear_terms",
    "observer_gain",
    "observer_rhs",
    "observer_trapezoid_step",
    "plant_advance",
    "plant_derivatives",
    "reference_trajectory",
    "rk4_step",
    "sat",
    "sliding_surface",
    "switching",
    "switching_gain",
    "tsmc_ndo_torque",
    "viscous_friction",
]
