"""Parameters of the MWIP, Tables 2 and 3 of [1]_.

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class MwipParams:
    """Physical parameters of the MWIP (Table 2 of [1]_), SI units.

    Parameters
    ----------
    mw : float
        Wheel mass [kg].
    Iw : float
        Wheel moment of inertia [kg.m2].
    r : float
        Wheel radius [m].
    mb : float
        Body mass [kg].
    Ib : float
        Body moment of inertia [kg.m2].
    l : float
        Distance from the wheel axle to the body's centre of gravity [m].
    Db : float
        Viscous resistance of the driving system [N.m.s/rad].
    Dw : float
        Viscous resistance of the ground [N.m.s/rad].
    g : float
        Gravitational acceleration [m/s2] (not stated in [1]_).
    """

    mw: float
    Iw: float
    r: float
    mb: float
    Ib: float
    l: float  # noqa: E741 - the paper's symbol
    Db: float
    Dw: float
    g: float

    def replace(self, **changes: float) -> MwipParams:
        """Return a copy with some fields changed.

        Parameters
        ----------
        **changes : float
            New values by field name, e.g. ``mb=300.0``.

        Returns
        -------
        MwipParams
            The changed copy.
        """
        values = {name: getattr(self, name) for name in self.__dataclass_fields__}
        unknown = set(changes) - set(values)
        if unknown:
            raise TypeError(f"unknown MWIP parameter(s): {', '.join(sorted(unknown))}")
        values.update(changes)
        return MwipParams(**values)


class Inertia(NamedTuple):
    """The lumped inertia constants below eq. (3) of [1]_.

    Attributes
    ----------
    m11 : float
        ``(mb + mw) r^2 + Iw`` [kg.m2].
    m12 : float
        ``mb l r`` [kg.m2].
    m22 : float
        ``mb l^2 + Ib`` [kg.m2].
    Gb : float
        ``mb g l`` [N.m].
    """

    m11: float
    m12: float
    m22: float
    Gb: float


def inertia(p: MwipParams) -> Inertia:
    """Lumped inertia constants of eq. (3) of [1]_.

    Parameters
    ----------
    p : MwipParams
        Physical parameters of Table 2, true or nominal.

    Returns
    -------
    Inertia
        ``(m11, m12, m22, Gb)``.
    """
    return Inertia(
        m11=(p.mb + p.mw) * p.r * p.r + p.Iw,
        m12=p.mb * p.l * p.r,
        m22=p.mb * p.l * p.l + p.Ib,
        Gb=p.mb * p.g * p.l,
    )


@dataclass(frozen=True)
class TsmcNdoGains:
    """Design parameters of the TSMC-NDO (Table 3 of [1]_).

    Parameters
    ----------
    gamma : float
        Reaching gain gamma > 0 of eq. (26) [kg2.m4/s2].
    c : float
        Sliding-surface slope of eq. (23) [1/s].
    d1, d2 : float
        Bounds on the observer error, Assumption 1, eq. (24) [N.m].
    c1, c2, c3, c4 : float
        Entries of the observer gain ``X = [[c1, c2], [c3, c4]]``, eq. (15)
        [N.m.s/rad].
    phi : float
        Boundary-layer width of eq. (34) [rad/s].
    Tf : float
        End time of the augmenting cubic, eq. (32) [s].
    """

    gamma: float = 3.0
    c: float = 3.0
    d1: float = 1.0
    d2: float = 1.0
    c1: float = 2000.0
    c2: float = 0.0
    c3: float = 0.0
    c4: float = 2000.0
    phi: float = 0.05
    Tf: float = 1.0

    @property
    def X(self) -> tuple[float, float, float, float]:
        """The observer gain matrix of eq. (15), row-major ``(c1, c2, c3, c4)``."""
        return (self.c1, self.c2, self.c3, self.c4)


@dataclass(frozen=True)
class TsmcGains:
    """Design parameters of the TSMC baseline, ref. [14] of [1]_ (Park and Tsuji 1999), as reconstructed.

    Section 4 of [1]_ gives "F = 0.7 F^, C = 3, Gamma = 3, D = 0.3, phi = 0.05"; the law itself is not
    restated there. See :func:`~.control.tsmc_torque`.

    Parameters
    ----------
    F_ratio : float
        ``F = F_ratio |f^|``, the bound on the model error of ``f`` [1].
    Gamma : float
        Reaching gain [rad/s2].
    D : float
        Bound on the unmodelled disturbance ``d`` [rad/s2].
    c : float
        Sliding-surface slope of eq. (23) [1/s].
    phi : float
        Boundary-layer width [rad/s].
    Tf : float
        End time of the augmenting cubic, eq. (32) [s]: the baseline is reconstructed on the same cubic,
        so by default it is the ``Tf`` of :class:`TsmcNdoGains` (Table 3 gives ``Tf`` only there).
    """

    F_ratio: float = 0.7
    Gamma: float = 3.0
    D: float = 0.3
    c: float = 3.0
    phi: float = 0.05
    Tf: float = TsmcNdoGains().Tf


@dataclass(frozen=True)
class LqrGains:
    """The LQR baseline of Section 4 of [1]_: ``u = -(K1 omega_w + K2 theta_b + K3 omega_b)``.

    The OCR dropped the decimal points; ``K = [-43.141, -962.2, -255.2]`` is the only
    placement that stabilises and gives ``u(0) = -168 N.m`` as in Fig. 5 (docs/equations.md).

    Parameters
    ----------
    K1 : float
        Gain on ``omega_w`` [N.m.s/rad].
    K2 : float
        Gain on ``theta_b`` [N.m/rad].
    K3 : float
        Gain on ``omega_b`` [N.m.s/rad].
    """

    K1: float = -43.141
    K2: float = -962.2
    K3: float = -255.2


#: The true plant of Table 2 of [1]_ (mw read as 29.0 kg, see docs/equations.md).
TRUE = MwipParams(mw=29.0, Iw=0.6, r=0.254, mb=310.6, Ib=65.0, l=0.317, Db=0.1, Dw=4.0, g=9.81)

#: The nominal model known to the controller and the observer: the nominal body
#: of Table 2, no friction (friction is part of the lumped disturbance, eq. 7).
NOMINAL = MwipParams(mw=29.0, Iw=0.6, r=0.254, mb=210.6, Ib=55.0, l=0.267, Db=0.0, Dw=0.0, g=9.81)

#: Table 3 of [1]_.
TSMC_NDO_GAINS = TsmcNdoGains()

#: Section 4 of [1]_: the TSMC baseline and the LQR baseline.
TSMC_GAINS = TsmcGains()
LQR_GAINS = LqrGains()

#: The MWIP's state x of eq. (4), in this order: the plant's outputs, every controller's inputs.
STATE = ("theta_w", "omega_w", "theta_b", "omega_b")

#: Section 4 of [1]_: the simulation runs 0-30 s with the step h = 1 ms (the FMUs' default experiment).
PAPER_STOP_TIME = 30.0
PAPER_STEP = 1e-3

#: Section 4 of [1]_: ``(theta_w, omega_w, theta_b, omega_b)`` at t = 0.
PAPER_INITIAL_STATE = (0.0, 0.0, -10.0 * math.pi / 180.0, 0.0)

#: Eq. (31) of [1]_: ``tau_ex = amplitude sin(omega t + phase)``, as
#: ``(amplitude [N.m], omega [rad/s], phase [rad])``.
PAPER_DISTURBANCE = (100.0, 2.0, math.pi / 2.0)
