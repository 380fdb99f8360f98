r"""A cvxpy certificate that the observer error decays uniformly: ``tau_tilde' = -X M^-1(theta_b) tau_tilde`` (11).

With ``L(theta_b) = X M^-1(theta_b)``, the error decays at rate ``alpha`` in the
norm of ``P`` if there is one ``P > 0`` with

.. math::

    P L(\theta_b) + L(\theta_b)^T P \succeq 2 \alpha P \quad \text{for every } \theta_b \text{ in the domain.}

Congruence with ``M^`` (``M^T (.) M``) turns this into

.. math::

    F(c) = M^T Y + Y^T M - 2 \alpha M^T P M \succeq 0, \quad Y = P X, \quad M = M_0 + c M_1,\ c = \cos\theta_b,

which is affine in ``P`` for fixed ``alpha`` and concave in ``c`` (its ``c^2``
term is ``-2 alpha M_1^T P M_1``, negative semidefinite). A concave matrix
function of ``c`` is PSD on an interval if it is PSD at the ends, so the two
ends of the ``cos theta_b`` range suffice. ``alpha`` is maximised by
bisection on the feasibility of that LMI. Every certificate is re-checked in
numpy on a dense grid of ``theta_b`` by eigenvalues (a residual check that
does not trust the solver).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from mwip.core import NOMINAL, MwipParams, inertia, mass_matrix, observer_gain


@dataclass
class Certificate:
    """The outcome of :func:`certify`.

    Attributes
    ----------
    X : tuple of float
        Observer gain, row-major.
    theta_max : float
        The domain is ``|theta_b| <= theta_max`` [rad].
    certified : bool
        True if some ``alpha > 0`` and ``P`` were found and passed the numpy re-check.
    alpha : float
        Certified decay rate [1/s] (0 if none).
    P : list of list of float
        The Lyapunov matrix.
    min_recheck_eigenvalue : float
        Smallest eigenvalue of ``P L + L^T P - 2 alpha P`` over the grid, relative to ``||P||``.
    alpha_upper : float
        ``min over theta_b of the smallest real part of the eigenvalues of L``:
        no certificate can exceed it.
    message : str
        Why there is no certificate, if there is none.
    """

    X: tuple[float, float, float, float]
    theta_max: float
    certified: bool
    alpha: float = 0.0
    P: list[list[float]] = field(default_factory=list)
    min_recheck_eigenvalue: float = float("nan")
    alpha_upper: float = float("nan")
    message: str = ""


def _matrices(nominal: MwipParams, c: float) -> np.ndarray:
    return np.array(mass_matrix(inertia(nominal), c)).reshape(2, 2)


def _feasible(alpha: float, X: np.ndarray, ends: list[np.ndarray], margin: float):
    import cvxpy as cp

    P = cp.Variable((2, 2), symmetric=True)
    constraints = [P >> np.eye(2)]
    for M in ends:
        Y = P @ X
        F = M.T @ Y + Y.T @ M - 2.0 * alpha * (M.T @ P @ M)
        constraints.append((F + F.T) / 2 >> margin * np.eye(2))
    problem = cp.Problem(cp.Minimize(cp.trace(P)), constraints)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "may be inaccurate": the numpy re-check decides
            problem.solve(solver=cp.CLARABEL)
    except Exception:  # a solver failure is no certificate
        return None
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None
    return np.array(P.value)


def _recheck(X: tuple[float, ...], P: np.ndarray, alpha: float, theta_max: float, nominal: MwipParams) -> float:
    worst = float("inf")
    for theta in np.linspace(-theta_max, theta_max, 721):
        L = np.array(observer_gain(inertia(nominal), X, math.cos(theta))).reshape(2, 2)
        Q = P @ L + L.T @ P - 2.0 * alpha * P
        worst = min(worst, float(np.linalg.eigvalsh((Q + Q.T) / 2).min()) / float(np.linalg.norm(P, 2)))
    return worst


def alpha_upper_bound(X: tuple[float, ...], theta_max: float, nominal: MwipParams = NOMINAL) -> float:
    """The smallest real part of an eigenvalue of ``L(theta_b)`` over the domain (a necessary bound on alpha).

    Parameters
    ----------
    X : tuple of float
        Observer gain, row-major (eq. 15).
    theta_max : float
        Domain half-width [rad].
    nominal : MwipParams, optional
        The observer's model.

    Returns
    -------
    float
        The bound [1/s]; negative if the frozen error dynamics are unstable somewhere.
    """
    worst = float("inf")
    for theta in np.linspace(-theta_max, theta_max, 721):
        L = np.array(observer_gain(inertia(nominal), X, math.cos(theta))).reshape(2, 2)
        worst = min(worst, float(np.linalg.eigvals(L).real.min()))
    return worst


def certify(
    X: tuple[float, float, float, float],
    theta_max: float = math.pi,
    nominal: MwipParams = NOMINAL,
    iterations: int = 30,
) -> Certificate:
    """Maximise the uniform decay rate of eq. (11)'s homogeneous part over ``|theta_b| <= theta_max``.

    Parameters
    ----------
    X : tuple of float
        Observer gain ``(c1, c2, c3, c4)`` of eq. (15).
    theta_max : float, optional
        Domain half-width [rad], at most pi.
    nominal : MwipParams, optional
        The observer's model.
    iterations : int, optional
        Bisection steps on alpha.

    Returns
    -------
    Certificate
        The largest certified rate and its ``P``, or the reason there is none.
    """
    X = tuple(float(x) for x in X)
    Xm = np.array(X).reshape(2, 2)
    theta_max = min(float(theta_max), math.pi)
    ends = [_matrices(nominal, math.cos(theta_max)), _matrices(nominal, 1.0)]
    upper = alpha_upper_bound(X, theta_max, nominal)
    cert = Certificate(X=X, theta_max=theta_max, certified=False, alpha_upper=upper)
    if not upper > 0.0:
        cert.message = (
            f"no certificate: L = X M^-1 has an eigenvalue with real part {upper:.4g} <= 0 on the domain, "
            "so the frozen error dynamics do not decay there"
        )
        return cert
    scale = float(np.abs(Xm).max()) * float(np.abs(ends[1]).max())
    margin = 1e-9 * scale
    lo, hi, best = 0.0, upper, None
    P0 = _feasible(0.0, Xm, ends, margin)
    if P0 is None:
        cert.message = "no certificate: no common P > 0 even for alpha = 0 (the LMI is infeasible)"
        return cert
    best = (0.0, P0)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        P = _feasible(mid, Xm, ends, margin)
        if P is None:
            hi = mid
        else:
            lo, best = mid, (mid, P)
    alpha, P = best
    recheck = _recheck(X, P, alpha, theta_max, nominal)
    if alpha <= 0.0:
        cert.message = "no certificate with alpha > 0"
        return cert
    if recheck < -1e-6:
        alpha *= 0.999
        recheck = _recheck(X, P, alpha, theta_max, nominal)
    cert.certified = recheck >= -1e-6
    cert.alpha, cert.P, cert.min_recheck_eigenvalue = alpha, P.tolist(), recheck
    if not cert.certified:
        cert.message = f"the solver's P failed the numpy re-check (min eigenvalue {recheck:.3g})"
    return cert


#: The paper's gain (Table 3) and a gain that meets condition (15) (c_i >= 0, invertible) and is still bad.
PAPER_X = (2000.0, 0.0, 0.0, 2000.0)
BAD_X = (0.0, 2000.0, 2000.0, 0.0)


def claim_observer_lmi(user_X: list[tuple[float, float, float, float]] | None = None) -> tuple:
    """The LMI certificate for the paper's ``X``, for a bad ``X`` that meets (15), and for user-given gains.

    Parameters
    ----------
    user_X : list of tuple of float, optional
        More gains to certify.

    Returns
    -------
    claim : Claim
        The verdict on the paper's ``X``.
    certificate : Certificate
        The paper's ``X`` on all ``theta_b``.
    rate_curve : list of tuple of float
        ``(theta_max, alpha)`` over growing domains, for the plot.
    """
    from .claims import FAILS, HOLDS, HOLDS_ON_DOMAIN, Claim

    full = certify(PAPER_X, math.pi)
    upright = certify(PAPER_X, math.pi / 2)
    bad = certify(BAD_X, math.pi / 2)
    others = [certify(tuple(X), math.pi) for X in (user_X or [])]
    curve = [(th, certify(PAPER_X, th).alpha) for th in np.linspace(0.1, math.pi, 6)]

    def summary(c: Certificate) -> dict:
        return {
            "X": list(c.X),
            "domain_abs_theta_b_max": c.theta_max,
            "certified": c.certified,
            "alpha": c.alpha,
            "P": c.P,
            "alpha_upper_bound": c.alpha_upper,
            "numpy_recheck_min_eigenvalue": c.min_recheck_eigenvalue,
            "message": c.message,
        }

    if full.certified:
        verdict, domain = HOLDS, "every theta_b (|theta_b| <= pi)"
    elif upright.certified:
        verdict, domain = HOLDS_ON_DOMAIN, "|theta_b| <= pi/2"
    else:
        verdict, domain = FAILS, "none"
    claim = Claim(
        id="observer_lmi",
        statement="The observer error dynamics tau_tilde' = -X M^-1(theta_b) tau_tilde decay uniformly: a common "
        "P > 0 and alpha > 0 with P X M^-1 + (X M^-1)^T P >= 2 alpha P on the domain (cvxpy, Clarabel)",
        equation="(11)-(12), (14)-(15)",
        verdict=verdict,
        domain=f"X = 2000 I (Table 3): {domain}, alpha = {full.alpha if full.certified else upright.alpha:.4g} 1/s",
        examples=2 + 1 + len(others) + len(curve),
        evidence={
            "paper_X_all_theta": summary(full),
            "paper_X_upright": summary(upright),
            "bad_X_meets_condition_15": summary(bad),
            "user_X": [summary(c) for c in others],
            "rate_over_domain": [[float(a), float(b)] for a, b in curve],
        },
        counterexample=None if full.certified else {"X": list(PAPER_X), "why": full.message},
    )
    return claim, full, curve
