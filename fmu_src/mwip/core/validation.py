"""Parameter validation, once: the FMUs check their parameters with it, and so does the CLI before a run.

Each ``*_problems`` function takes the parameters by FMI variable name and
returns one readable line per problem, naming the parameter, its value and
the allowed range. An empty list means valid. The functions accept any
mapping that holds the names they check (missing names are reported).

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from .model import det_mass_matrix, mass_matrix
from .params import Inertia, MwipParams, inertia

#: The operating range of ``theta_b`` [rad]: the body is upright while ``|theta_b| < pi/2``.
OPERATING_RANGE = (-0.5 * math.pi, 0.5 * math.pi)

_PHYSICAL = ("mw", "Iw", "r", "mb", "Ib", "l")
_NOMINAL = (*_PHYSICAL, "g")


def _value(p: Mapping[str, object], name: str, problems: list[str]) -> float | None:
    if name not in p:
        problems.append(f"parameter {name} is missing")
        return None
    try:
        value = float(p[name])
    except (TypeError, ValueError):
        problems.append(f"parameter {name} = {p[name]!r} is not a number")
        return None
    if not math.isfinite(value):
        problems.append(f"parameter {name} = {value!r} is not finite")
        return None
    return value


def _check(p: Mapping[str, object], names: tuple[str, ...], ok: Callable[[float], bool], allowed: str) -> list[str]:
    problems: list[str] = []
    for name in names:
        value = _value(p, name, problems)
        if value is not None and not ok(value):
            problems.append(f"parameter {name} = {value!r} is out of range: allowed {allowed}")
    return problems


def positive(p: Mapping[str, object], *names: str) -> list[str]:
    """Problems of parameters that must be finite and > 0 (masses, inertias, lengths of eq. (3), gains).

    Parameters
    ----------
    p : mapping
        Parameters by name.
    *names : str
        The names to check.

    Returns
    -------
    list of str
        One line per problem: a name that is missing, a value that is not a finite number or is out of range.
    """
    return _check(p, names, lambda v: v > 0.0, "(0, inf)")


def non_negative(p: Mapping[str, object], *names: str) -> list[str]:
    """Problems of parameters that must be finite and >= 0 (frictions of eq. (5), bounds of eq. (24)).

    As :func:`positive` (the same arguments, one line per problem), with the range ``[0, inf)``.

    Parameters
    ----------
    p, *names : as in :func:`positive`
    """
    return _check(p, names, lambda v: v >= 0.0, "[0, inf)")


def finite(p: Mapping[str, object], *names: str) -> list[str]:
    """Problems of parameters that must be finite (initial values of eq. (4), the disturbance of eq. (31), gains).

    As :func:`positive` (the same arguments, one line per problem), but any finite value is in range.

    Parameters
    ----------
    p, *names : as in :func:`positive`
    """
    return _check(p, names, lambda v: True, "(-inf, inf)")


def nominal_model_problems(k_hat: Inertia) -> list[str]:
    """Problems of a nominal model on which the TSMC-NDO law cannot be built.

    The law (25) divides by ``D2 = m11 + m12 cos(theta_b)`` (the entry
    ``M21`` of eq. (4)) and the observer gain (15) by ``A = det M``
    (eq. (17)); both must stay > 0 over :data:`OPERATING_RANGE`. There
    ``cos(theta_b)`` runs over (0, 1], ``D2`` is linear in it and ``A`` falls
    with its square, so their least values are at ``cos = 0`` or ``cos = 1``.

    Parameters
    ----------
    k_hat : Inertia
        Nominal lumped constants.

    Returns
    -------
    list of str
        One line per problem.
    """
    a_min = min(det_mass_matrix(k_hat, c) for c in (0.0, 1.0))
    d2_min = min(mass_matrix(k_hat, c)[2] for c in (0.0, 1.0))
    problems = []
    if not a_min > 0.0:
        problems.append(
            f"nominal model: A = det M = m11 m22 - m12^2 cos^2(theta_b) falls to {a_min!r} on |theta_b| < pi/2; "
            "allowed (0, inf) everywhere (eq. (17))"
        )
    if not d2_min > 0.0:
        problems.append(
            f"nominal model: D2 = m11 + m12 cos(theta_b) falls to {d2_min!r} on |theta_b| < pi/2; "
            "allowed (0, inf) everywhere (eq. (25))"
        )
    return problems


def nominal_model(p: Mapping[str, object]) -> MwipParams:
    """The controllers' nominal model from their parameters (friction is part of the lumped disturbance).

    The one construction of it: the controller FMUs and this module's checks use it.

    Parameters
    ----------
    p : mapping
        Parameters by FMI name (``mw, Iw, r, mb, Ib, l, g`` of Table 2, eq. (3)).

    Returns
    -------
    MwipParams
        The model, with ``Db = Dw = 0``.
    """
    return MwipParams(**{name: float(p[name]) for name in _NOMINAL}, Db=0.0, Dw=0.0)


def _nominal(p: Mapping[str, object]) -> list[str]:
    problems = positive(p, *_PHYSICAL) + non_negative(p, "g")
    if not problems:
        problems += nominal_model_problems(inertia(nominal_model(p)))
    return problems


def plant_problems(p: Mapping[str, object]) -> list[str]:
    """Problems of ``MwipPlant.fmu``'s parameters: Table 2, eqs. (3)-(5) and (31).

    Parameters
    ----------
    p : mapping
        Parameters by FMI name: the plant of Table 2, its initial state, the disturbance of eq. (31)
        and ``max_substep``.

    Returns
    -------
    list of str
        One line per problem.
    """
    problems = positive(p, *_PHYSICAL, "max_substep") + non_negative(p, "Db", "Dw", "g")
    problems += finite(p, "theta_w0", "omega_w0", "omega_b0", "tau_ex_amplitude", "tau_ex_omega", "tau_ex_phase")
    problems += _check(p, ("theta_b0",), lambda v: OPERATING_RANGE[0] < v < OPERATING_RANGE[1], "(-pi/2, pi/2)")
    return problems


def tsmc_ndo_problems(p: Mapping[str, object]) -> list[str]:
    """Problems of ``TsmcNdoController.fmu``'s parameters: Table 3 of [1]_, eqs. (15), (23)-(26), (34).

    Parameters
    ----------
    p : mapping
        Parameters by FMI name: the nominal model and the gains of Table 3.

    Returns
    -------
    list of str
        One line per problem.
    """
    # Tf = 0: no augmenting function (v = 0, eq. 33).
    problems = _nominal(p) + positive(p, "gamma", "c", "phi") + non_negative(p, "d1", "d2", "Tf")
    gain = non_negative(p, "c1", "c2", "c3", "c4")
    problems += gain
    if not gain:
        c1, c2, c3, c4 = (float(p[name]) for name in ("c1", "c2", "c3", "c4"))
        if c1 * c4 - c2 * c3 == 0.0:
            problems.append(
                f"observer gain X = [[c1, c2], [c3, c4]] = [[{c1!r}, {c2!r}], [{c3!r}, {c4!r}]] is singular; "
                "allowed: det X != 0 (eq. (15) inverts it)"
            )
    return problems


def tsmc_problems(p: Mapping[str, object]) -> list[str]:
    """Problems of ``TsmcController.fmu``'s parameters: the nominal model of eq. (8) and the law of ref. [14].

    Parameters
    ----------
    p : mapping
        By FMI name, the nominal model and the gains of :class:`~.params.TsmcGains`.

    Returns
    -------
    list of str
        One line per problem.
    """
    return _nominal(p) + positive(p, "c", "phi") + non_negative(p, "F_ratio", "D", "Gamma", "Tf")


def lqr_problems(p: Mapping[str, object]) -> list[str]:
    """Problems of ``LqrController.fmu``'s parameters: the gains K of Section 4 (``u = -K x``, x of eq. (4)).

    Parameters
    ----------
    p : mapping
        ``K1, K2, K3`` by FMI name (any finite values).

    Returns
    -------
    list of str
        One line per problem.
    """
    return finite(p, "K1", "K2", "K3")


#: The check of each FMU, by model identifier.
PROBLEMS: dict[str, Callable[[Mapping[str, object]], list[str]]] = {
    "MwipPlant": plant_problems,
    "TsmcNdoController": tsmc_ndo_problems,
    "TsmcController": tsmc_problems,
    "LqrController": lqr_problems,
}
