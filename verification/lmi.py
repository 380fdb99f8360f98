r"""A cvxpy certificate that the observer error decays uniformly: ``tau_tilde' = -X M^-1(theta_b) tau_tilde`` (11)-(12).

The observer is eqs. (13)-(18) of the paper; its gain is ``L(theta_b) = X M^-1(theta_b)`` (14) with ``X``
of (15). The error decays at rate ``alpha`` in the norm of ``P`` if there is one ``P > 0`` with

.. math::

    P L(\theta_b) + L(\theta_b)^T P \succeq 2 \alpha P \quad \text{for every } \theta_b \text{ in the domain.}

Congruence with ``M^`` (``M^T (.) M``) turns this into

.. math::

    F(c) = M^T Y + Y^T M - 2 \alpha M^T P M \succeq 0, \quad Y = P X, \quad M = M_0 + c M_1,\ c = \cos\theta_b,

which is affine in ``P`` for fixed ``alpha`` and concave in ``c`` (its ``c^2``
term is ``-2 alpha M_1^T P M_1``, negative semidefinite). A concave matrix
function of ``c`` is PSD on an interval if it is PSD at the ends, so the SDP
imposes the LMI at the two ends of the ``cos theta_b`` range only.

How a certificate is made (each step guards against one way a solver can mislead):

1. ``alpha`` is maximised by bisection on the feasibility of that LMI; only a
   solve whose status is ``cvxpy.OPTIMAL`` counts as feasible
   (``OPTIMAL_INACCURATE`` does not).
2. The bisection's largest feasible rate ``alpha_edge`` sits on the boundary
   of feasibility, where a solver's ``P`` is feasible only up to its
   tolerance. The certified rate is backed off, ``alpha = (1 - BACKOFF)
   alpha_edge`` with ``BACKOFF = 0.1``, and the LMI is solved once more there
   with a margin ``F(c) >= eps I``, so the ``P`` returned is strictly inside
   the feasible set. 10 % is cheap (the rate is a design figure, not a tight
   one) and leaves ``L - 2 alpha P >= 2 BACKOFF alpha_edge P``-sized slack, far
   above the ~1e-16 relative rounding of a float ``P``.
3. The returned ``P`` is re-checked exactly, without the solver and without
   the endpoint argument, by :func:`exact_check`: ``P``, ``X``, ``alpha`` and
   the model constants are converted to rationals (``fractions.Fraction`` of a
   float is exact), the 2x2 matrix ``d(c) L(c)`` with ``d = det M`` is built
   as polynomials in ``c`` with rational coefficients, and positivity of its
   trace and determinant (a 2x2 symmetric matrix is positive definite iff
   both are) is proven on the whole ``c`` range by Sturm root counting. If the
   final solve is not ``OPTIMAL`` or the exact check does not pass, the claim
   gets an unmet premise and is ``inconclusive``: a solver's ``P`` that fails
   proves nothing about whether some other ``P`` exists.

4. A solver's ``INFEASIBLE`` is not taken on its word either: its dual
   certificate is re-checked exactly by :func:`farkas_check` (Farkas' lemma in
   rational arithmetic). Only a proven infeasibility counts against a gain; an
   unproven one leaves an unmet premise.

A numpy eigenvalue re-check on a grid of ``theta_b`` is still reported
(``min_recheck_eigenvalue``), for information only.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from mwip.core import NOMINAL, Inertia, MwipParams, inertia, mass_matrix, observer_gain

#: Fraction of the bisection's edge rate given up, so the certified ``P`` is strictly feasible.
BACKOFF = 0.1

#: LMI margins ``F(c) >= margin * scale * I``, relative to ``scale = max|X| max|M(0)|``: a tiny one in the
#: bisection (it finds the edge), one 1000x larger in the final solve (its P must be strictly feasible).
BISECTION_MARGIN = 1e-9
FINAL_MARGIN = 1e-6

#: Premise names, as they appear in the claim's ``premises``.
SOLVER_PREMISE = "the SDP solver returned OPTIMAL"
EXACT_PREMISE = "the returned P is certified exactly on the theta_b range"
BISECTION_PREMISE = "the bisection found a feasible alpha > 0"
FARKAS_PREMISE = "the solver's infeasibility certificate passes the exact Farkas check"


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
        True if the final solve was ``OPTIMAL`` with ``alpha > 0`` and its ``P`` passed :func:`exact_check`.
    alpha : float
        Certified decay rate [1/s], ``(1 - BACKOFF) alpha_edge`` (0 if none).
    P : list of list of float
        The Lyapunov matrix of the final solve (exactly symmetric).
    min_recheck_eigenvalue : float
        Smallest eigenvalue of ``P L + L^T P - 2 alpha P`` over a numpy grid, relative to ``||P||`` (information).
    alpha_upper : float
        ``min over theta_b of the smallest real part of the eigenvalues of L``:
        no certificate can exceed it.
    message : str
        Why there is no certificate, if there is none.
    alpha_edge : float
        The bisection's largest rate with an ``OPTIMAL`` feasible solve [1/s].
    status : str
        cvxpy status of the solve the outcome rests on: the final solve at ``alpha``, or the
        ``alpha = 0`` solve if that one was not ``OPTIMAL`` ("" if no solve was needed).
    exact : dict
        The result of :func:`exact_check` on the final ``P`` (empty if there was none).
    farkas : dict
        The result of :func:`farkas_check` when the ``alpha = 0`` solve said ``INFEASIBLE`` (else empty).
    """

    X: tuple[float, float, float, float]
    theta_max: float
    certified: bool
    alpha: float = 0.0
    P: list[list[float]] = field(default_factory=list)
    min_recheck_eigenvalue: float = float("nan")
    alpha_upper: float = float("nan")
    message: str = ""
    alpha_edge: float = 0.0
    status: str = ""
    exact: dict[str, Any] = field(default_factory=dict)
    farkas: dict[str, Any] = field(default_factory=dict)


def _matrices(nominal: MwipParams, c: float) -> np.ndarray:
    return np.array(mass_matrix(inertia(nominal), c)).reshape(2, 2)


def _solve(
    alpha: float, X: np.ndarray, ends: list[np.ndarray], margin: float, duals: dict | None = None
) -> tuple[np.ndarray | None, str]:
    """One SDP at fixed ``alpha``; ``P`` only if the status is ``OPTIMAL`` (else ``None``), and the status.

    With ``duals`` (a dict), an ``INFEASIBLE`` solve leaves there the solver's certificate of it: ``"W"``
    for ``P >= I`` and ``"Z"``, one per end, for the LMI (:func:`farkas_check` re-checks them exactly).
    """
    import cvxpy as cp

    P = cp.Variable((2, 2), symmetric=True)
    constraints = [P >> np.eye(2)]  # the LMI is homogeneous in P: P >= I only fixes its scale
    for M in ends:
        Y = P @ X
        F = M.T @ Y + Y.T @ M - 2.0 * alpha * (M.T @ P @ M)
        constraints.append((F + F.T) / 2 >> margin * np.eye(2))
    problem = cp.Problem(cp.Minimize(cp.trace(P)), constraints)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "may be inaccurate": such a status is rejected below anyway
            problem.solve(solver=cp.CLARABEL)
    except Exception as exc:  # a solver failure is no certificate
        return None, f"solver error: {type(exc).__name__}"
    status = str(problem.status)
    if duals is not None and status == cp.INFEASIBLE:
        duals["W"] = constraints[0].dual_value
        duals["Z"] = [c.dual_value for c in constraints[1:]]
    # Only OPTIMAL counts: OPTIMAL_INACCURATE means the solver stopped outside its tolerances, so the
    # P it returns may violate the LMI by more than they allow.
    if status != cp.OPTIMAL or P.value is None:
        return None, status
    Pv = np.array(P.value, dtype=float)
    Pv[1, 0] = Pv[0, 1]  # exactly symmetric, so its rational image is the symmetric matrix certified
    return Pv, status


def _feasible(alpha: float, X: np.ndarray, ends: list[np.ndarray], margin: float):
    """``P`` if the LMI at ``alpha`` was solved ``OPTIMAL``, else ``None`` (the bisection's oracle)."""
    return _solve(alpha, X, ends, margin)[0]


def _rational(x: float):
    """The exact rational value of a float, as a sympy ``Rational`` (``Fraction(float)`` is exact)."""
    import sympy as sp

    f = Fraction(float(x))
    return sp.Rational(f.numerator, f.denominator)


def _sign_witness(p, a, b):
    """Exactly decide whether the polynomial ``p`` (sympy ``Poly`` over QQ) is positive on ``[a, b]``.

    Returns ``(True, None)`` if ``p > 0`` on all of ``[a, b]``: ``p(a) > 0`` and, by Sturm's theorem
    (``count_roots``), ``p`` has no real root in ``[a, b]``, so by the intermediate value theorem it never
    changes sign there. Otherwise ``(False, w)``: ``w`` is a rational point of ``[a, b]`` where ``p(w) < 0``,
    or ``None`` if ``p >= 0`` there but touches 0. The witness search is complete: the roots in ``[a, b]``
    are isolated in disjoint rational intervals, ``p`` has one sign on each gap between consecutive roots,
    and every gap contains one of the points tried (an interval's end, or a midpoint between intervals).
    """
    import sympy as sp

    if p.is_zero:
        return False, None
    if p.eval(a) > 0 and p.count_roots(a, b) == 0:
        return True, None
    intervals = [(sp.Rational(lo), sp.Rational(hi)) for (lo, hi), _ in p.intervals(inf=a, sup=b)]
    intervals.sort()
    points = {a, b}
    for lo, hi in intervals:
        points.update((lo, hi))
    for (_, hi), (lo, _) in zip(intervals, intervals[1:]):
        points.add((hi + lo) / 2)
    values = [(p.eval(w), w) for w in points if a <= w <= b]
    worst_value, worst = min(values)
    return False, (worst if worst_value < 0 else None)


def _c_range(theta_max: float):
    """The exact rational interval ``[c_min, 1]`` that contains ``cos theta_b`` for ``|theta_b| <= theta_max``.

    ``math.cos`` is within one ulp (<= 2**-53 for |c| <= 1) of the true cosine, so ``c_min`` is widened by
    ``2**-52`` (and clipped to -1, below which no cosine lies): the checked range covers the true one.
    """
    import sympy as sp

    c_min = max(_rational(math.cos(theta_max)) - sp.Rational(1, 2**52), sp.Integer(-1))
    return c_min, sp.Integer(1)


def exact_check(
    X: tuple[float, ...],
    P: list[list[float]] | np.ndarray,
    alpha: float,
    theta_max: float,
    nominal: MwipParams = NOMINAL,
) -> dict[str, Any]:
    r"""Prove, in exact rational arithmetic, that ``P > 0`` and ``P L + L^T P - 2 alpha P > 0`` on the domain.

    ``L(c) = X M^-1(c)`` is the observer gain (14), ``c = cos theta_b`` and ``M`` the inertia matrix (4)
    of the observer's model. Method (a certificate: each step is exact, none uses the solver or a grid):

    - ``P``, ``X``, ``alpha`` and the model constants ``m11, m12, m22`` are turned into rationals;
      ``Fraction(float)`` is the float's exact value. ``M(c)`` is built by :func:`mwip.core.mass_matrix`
      itself, with a symbol for ``c``, so the check follows the model's own formula.
    - ``M^-1 = adj(M) / d`` with ``d(c) = det M(c) = m11 m22 - m12^2 c^2``. Where ``d > 0``,
      ``Q(c) = P L + L^T P - 2 alpha P = N(c) / d(c)`` with the polynomial matrix
      ``N = P X adj(M) + (P X adj(M))^T - 2 alpha d P`` (degree 2 in ``c``), so ``Q > 0 <=> N > 0``.
    - A 2x2 symmetric matrix is positive definite iff its trace and determinant are positive. ``tr N``
      (degree 2) and ``det N`` (degree 4) are polynomials in ``c`` with rational coefficients; each, and
      ``d``, is proven positive on the whole ``c`` range by Sturm root counting (:func:`_sign_witness`).
      No endpoint or concavity argument is used, so points between any grid are covered.
    - If ``tr N`` or ``det N`` is negative at a rational ``c`` (found exactly), ``Q(c)`` is not PSD there:
      that ``c`` is returned as an exact counterexample for this ``P`` and ``alpha``.

    Parameters
    ----------
    X : tuple of float
        Observer gain ``(c1, c2, c3, c4)`` of eq. (15), row-major.
    P : list of list of float or numpy.ndarray
        The 2x2 Lyapunov matrix; its off-diagonal entries are averaged exactly if they differ.
    alpha : float
        The decay rate to certify [1/s].
    theta_max : float
        The domain is ``|theta_b| <= theta_max`` [rad], at most pi.
    nominal : MwipParams, optional
        The observer's model.

    Returns
    -------
    dict
        ``passed`` (bool: all of ``P > 0``, ``d > 0``, ``tr N > 0``, ``det N > 0`` proven on the range),
        the parts (``P_positive_definite``, ``det_M_positive``, ``trace_positive``, ``det_positive``),
        ``method``, ``cos_theta_b_range``, the approximate minima ``min_trace``/``min_det`` of ``tr Q`` and
        ``det Q`` over the range (floats, from the exact polynomials on a 2001-point grid plus any
        counterexample) and ``counterexample`` (``None``, or the ``theta_b`` where ``Q`` is not PSD).
    """
    import sympy as sp

    c = sp.Symbol("c")
    a, b = _c_range(min(float(theta_max), math.pi))
    Pq = [[_rational(v) for v in row] for row in np.asarray(P, dtype=float).tolist()]
    p01 = (Pq[0][1] + Pq[1][0]) / 2
    Pm = sp.Matrix([[Pq[0][0], p01], [p01, Pq[1][1]]])
    Xm = sp.Matrix(2, 2, [_rational(v) for v in X])
    al = _rational(alpha)
    k = inertia(nominal)
    kq = Inertia(*(_rational(v) for v in k))
    M = sp.Matrix(2, 2, list(mass_matrix(kq, c)))  # eq. (4), the model's own formula with c symbolic
    d = sp.Poly(sp.expand(M.det()), c, domain="QQ")
    adj = M.adjugate()
    PXA = Pm * Xm * adj
    N = (PXA + PXA.T - 2 * al * d.as_expr() * Pm).applyfunc(sp.expand)
    tr = sp.Poly(N.trace(), c, domain="QQ")
    det = sp.Poly(sp.expand(N.det()), c, domain="QQ")

    p_pd = bool(Pm[0, 0] > 0 and Pm.det() > 0)  # Sylvester's criterion, exact
    d_ok, _ = _sign_witness(d, a, b)
    tr_ok, tr_w = _sign_witness(tr, a, b)
    det_ok, det_w = _sign_witness(det, a, b)

    counterexample = None
    if d_ok:
        for which, w in (("trace", tr_w), ("det", det_w)):
            if w is not None:
                Nw = np.array(N.subs(c, w).evalf(30).tolist(), dtype=float) / float(d.eval(w))
                counterexample = {
                    "theta_b": math.acos(max(-1.0, min(1.0, float(w)))),
                    "cos_theta_b": float(w),
                    "negative": f"{which} of P L + L^T P - 2 alpha P",
                    "min_eigenvalue": float(np.linalg.eigvalsh(Nw).min()),
                }
                break

    # Informational minima, in floats: tr Q = tr N / d, det Q = det N / d^2.
    grid = np.linspace(float(a), float(b), 2001)
    if counterexample is not None:
        grid = np.append(grid, counterexample["cos_theta_b"])

    def values(poly):
        return np.polyval([float(x) for x in poly.all_coeffs()], grid)

    dv = values(d)
    return {
        "method": "exact rationals + Sturm: tr(d L_P) > 0 and det(d L_P) > 0 as polynomials in cos theta_b, "
        "d = det M > 0, P > 0 by Sylvester (no solver, no grid, no endpoint argument)",
        "passed": bool(p_pd and d_ok and tr_ok and det_ok),
        "P_positive_definite": p_pd,
        "det_M_positive": bool(d_ok),
        "trace_positive": bool(tr_ok),
        "det_positive": bool(det_ok),
        "cos_theta_b_range": [float(a), float(b)],
        "min_trace": float(np.min(values(tr) / dv)),
        "min_det": float(np.min(values(det) / dv**2)),
        "counterexample": counterexample,
    }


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


def farkas_check(
    X: tuple[float, ...], alpha: float, ends: list[np.ndarray], margin: float, duals: dict
) -> dict[str, Any]:
    r"""Re-check a solver's "infeasible" exactly, from its dual certificate (Farkas' lemma for the LMI).

    The problem is: find ``P`` with ``P >= I`` and ``F_i(P) = M_i^T P X + X^T P M_i - 2 alpha M_i^T P M_i
    >= margin I`` at each end ``M_i``. Its adjoint is ``F_i*(Z) = X Z M_i^T + M_i Z X^T - 2 alpha M_i Z M_i^T``
    (``tr(F_i(P) Z) = tr(P F_i*(Z))``). If symmetric ``Z_i >= 0`` and ``W = -sum F_i*(Z_i) >= 0`` with
    ``margin sum tr Z_i + tr W > 0``, any feasible ``P`` would give ``0 = tr(P (sum F_i*(Z_i) + W)) >= margin
    sum tr Z_i + tr W > 0``: there is none. The solver's ``Z_i`` are made exactly symmetric and rational, ``W``
    is computed from them exactly (not taken from the solver), and positive semidefiniteness of each 2x2 is
    decided by its diagonal and determinant, in rational arithmetic. The LMI being homogeneous in ``P``, no
    ``P`` with ``F_i(P) > 0`` exists either.

    Parameters
    ----------
    X : tuple of float
        Observer gain ``(c1, c2, c3, c4)``.
    alpha : float
        The rate of the solve.
    ends : list of numpy.ndarray
        The 2x2 matrices ``M`` of the solve.
    margin : float
        The solve's margin ``F_i >= margin I``.
    duals : dict
        From :func:`_solve`: ``"Z"`` (one per end).

    Returns
    -------
    dict
        ``passed``, ``Z_psd``, ``W_psd``, ``positive`` (``margin sum tr Z + tr W > 0``), ``W`` (as floats).
    """

    def q(x: float) -> Fraction:
        return Fraction(float(x))

    def mat(A) -> list[list[Fraction]]:
        return [[q(A[i][j]) for j in range(2)] for i in range(2)]

    def mul(A, B):
        return [[A[i][0] * B[0][j] + A[i][1] * B[1][j] for j in range(2)] for i in range(2)]

    def tr(A):
        return [[A[j][i] for j in range(2)] for i in range(2)]

    def psd(A) -> bool:
        return A[0][0] >= 0 and A[1][1] >= 0 and A[0][0] * A[1][1] - A[0][1] * A[1][0] >= 0

    zs = duals.get("Z") or []
    if len(zs) != len(ends) or any(z is None for z in zs):
        return {"passed": False, "Z_psd": False, "W_psd": False, "positive": False, "W": None}
    Xq, a, m = mat(np.reshape(X, (2, 2))), q(alpha), q(margin)
    W = [[Fraction(0)] * 2 for _ in range(2)]
    Z_psd, traces = True, Fraction(0)
    for M, Z in zip(ends, zs):
        Zn = np.asarray(Z, dtype=float)
        Zs = 0.5 * (Zn + Zn.T)
        Zq = mat(Zs)
        Zq[1][0] = Zq[0][1]  # exactly symmetric
        Z_psd &= psd(Zq)
        traces += Zq[0][0] + Zq[1][1]
        Mq = mat(M)
        XZM = mul(mul(Xq, Zq), tr(Mq))
        MZM = mul(mul(Mq, Zq), tr(Mq))
        for i in range(2):
            for j in range(2):
                W[i][j] -= XZM[i][j] + XZM[j][i] - 2 * a * MZM[i][j]
    W_psd = psd(W)
    positive = m * traces + W[0][0] + W[1][1] > 0
    return {
        "passed": bool(Z_psd and W_psd and positive),
        "Z_psd": bool(Z_psd),
        "W_psd": bool(W_psd),
        "positive": bool(positive),
        "W": [[float(x) for x in row] for row in W],
    }


def certify(
    X: tuple[float, float, float, float],
    theta_max: float = math.pi,
    nominal: MwipParams = NOMINAL,
    iterations: int = 16,
) -> Certificate:
    """Certify a uniform decay rate of eq. (11)-(12)'s homogeneous part over ``|theta_b| <= theta_max``.

    Parameters
    ----------
    X : tuple of float
        Observer gain ``(c1, c2, c3, c4)`` of eq. (15).
    theta_max : float, optional
        Domain half-width [rad], at most pi.
    nominal : MwipParams, optional
        The observer's model.
    iterations : int, optional
        Bisection steps on alpha. 16 locate ``alpha_edge`` to ``2**-16 alpha_upper`` (1.5e-5 relative),
        far finer than the 10 % back-off, at half the solves of the former 30.

    Returns
    -------
    Certificate
        The certified rate ``(1 - BACKOFF) alpha_edge`` and its exactly checked ``P``, or the reason there is none.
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
    duals: dict = {}
    P0, status0 = _solve(0.0, Xm, ends, BISECTION_MARGIN * scale, duals)
    if P0 is None:
        cert.status = status0
        if status0 == "infeasible":
            # The solver's word is not taken: its dual certificate is re-checked exactly (Farkas).
            cert.farkas = farkas_check(X, 0.0, ends, BISECTION_MARGIN * scale, duals)
        cert.message = f"no certificate: no common P > 0 even for alpha = 0 (solver status {status0})"
        if cert.farkas.get("passed"):
            cert.message += "; infeasibility proven: the solver's dual certificate passed the exact Farkas check"
        return cert
    lo, hi = 0.0, upper
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if _feasible(mid, Xm, ends, BISECTION_MARGIN * scale) is None:  # not OPTIMAL counts as infeasible
            hi = mid
        else:
            lo = mid
    cert.alpha_edge = lo
    if lo <= 0.0:
        cert.message = "no certificate with alpha > 0: no OPTIMAL solve above alpha = 0"
        return cert
    # Back off into the interior and solve again with FINAL_MARGIN (see the module notes).
    alpha = (1.0 - BACKOFF) * lo
    P, status = _solve(alpha, Xm, ends, FINAL_MARGIN * scale)
    cert.status = status
    if P is None:
        cert.message = f"the final solve at alpha = {alpha:.6g} returned status {status!r}, not OPTIMAL"
        return cert
    cert.P = P.tolist()
    cert.min_recheck_eigenvalue = _recheck(X, P, alpha, theta_max, nominal)
    cert.exact = exact_check(X, P, alpha, theta_max, nominal)
    cert.certified = cert.exact["passed"]
    if cert.certified:
        cert.alpha = alpha  # only a certified rate is reported as alpha (0 otherwise)
    else:
        cert.message = "the solver's P failed the exact re-check: " + ", ".join(
            k for k in ("P_positive_definite", "det_M_positive", "trace_positive", "det_positive") if not cert.exact[k]
        )
    return cert


def certificate_premises(cert: Certificate) -> list:
    """What a verdict resting on ``cert`` needs: an OPTIMAL solver status and an exactly checked ``P``.

    Parameters
    ----------
    cert : Certificate
        From :func:`certify`: its solver status, its ``P`` and that ``P``'s exact check.

    Returns
    -------
    list of Premise
        Each with whether it was met; empty where the verdict needs no solver (the eigenvalue bound decided).
    """
    from .claims import Premise

    where = f"|theta_b| <= {cert.theta_max:.4g}"
    if cert.alpha_edge > 0.0:  # a final solve was made: its status and its P's exact check
        premises = [
            Premise(
                SOLVER_PREMISE,
                cert.status == "optimal",  # cvxpy.OPTIMAL; nothing else counts
                f"{where}: final solve at alpha = {(1.0 - BACKOFF) * cert.alpha_edge:.6g}, status {cert.status!r}",
            )
        ]
        if cert.P:
            ex = cert.exact
            cx = ex.get("counterexample")
            detail = (
                f"{where}: {ex['method']}; passed = {ex['passed']}, min tr = {ex['min_trace']:.6g}, "
                f"min det = {ex['min_det']:.6g}"
            )
            if cx is not None:
                detail += f"; the solver's P violates the LMI at theta_b = {cx['theta_b']:.6g}"
            premises.append(Premise(EXACT_PREMISE, bool(ex["passed"]), detail))
        return premises
    if cert.status == "infeasible":  # a finding against X only once its dual certificate is proven
        f = cert.farkas
        detail = (
            f"{where}: solve at alpha = 0 INFEASIBLE; Farkas check: Z >= 0 {f.get('Z_psd')}, "
            f"W = -sum F*(Z) >= 0 {f.get('W_psd')}, margin sum tr Z + tr W > 0 {f.get('positive')}"
        )
        return [Premise(FARKAS_PREMISE, bool(f.get("passed")), detail)]
    if cert.status:  # the alpha = 0 solve was neither OPTIMAL nor INFEASIBLE
        return [Premise(SOLVER_PREMISE, False, f"{where}: solve at alpha = 0, status {cert.status!r}")]
    if cert.alpha_upper > 0.0 and "no OPTIMAL solve above" in cert.message:
        return [Premise(BISECTION_PREMISE, False, f"{where}: {cert.message}")]
    # No premise: the eigenvalue bound alpha_upper <= 0 decided, without a solver.
    return []


#: The paper's gain (Table 3) and a gain that meets condition (15) (c_i >= 0, invertible) and is still bad.
PAPER_X = (2000.0, 0.0, 0.0, 2000.0)
BAD_X = (0.0, 2000.0, 2000.0, 0.0)


def claim_observer_lmi(
    user_X: list[tuple[float, float, float, float]] | None = None,
    rate_curve: bool = True,
    X: tuple[float, float, float, float] = PAPER_X,
    nominal: MwipParams = NOMINAL,
) -> tuple:
    """The LMI certificate for ``X``, for a bad ``X`` that meets (15), and for user-given gains.

    The verdict is ``holds`` if ``X`` is certified on all ``theta_b``, ``holds-on-domain`` if
    only on ``|theta_b| <= pi/2`` (and the full-domain attempt failed for a definite reason), ``fails``
    otherwise. A final solve that is not ``OPTIMAL``, or a ``P`` that fails the exact re-check, is a
    solver artefact, not a counterexample to the claim (some other ``P`` may exist), so it makes the
    verdict ``inconclusive`` through an unmet premise; a ``theta_b`` where the solver's ``P`` provably
    violates the LMI is reported in that premise's detail and in the evidence.

    Parameters
    ----------
    user_X : list of tuple of float, optional
        More gains to certify.
    rate_curve : bool, optional
        Also certify ``X`` on six growing domains, for the report's plot (else empty).
    X : tuple of float, optional
        The observer gain the claim is on (the controller's ``c1 ... c4``; Table 3's by default).
    nominal : MwipParams, optional
        The observer's model.

    Returns
    -------
    claim : Claim
        The verdict on ``X``.
    certificate : Certificate
        ``X`` on all ``theta_b``.
    rate_curve : list of tuple of float
        ``(theta_max, alpha)`` over growing domains, for the plot.
    """
    from .claims import FAILS, HOLDS, HOLDS_ON_DOMAIN, Claim

    X = tuple(float(x) for x in X)
    full = certify(X, math.pi, nominal)
    upright = certify(X, math.pi / 2, nominal)
    bad = certify(BAD_X, math.pi / 2, nominal)
    others = [certify(tuple(other), math.pi, nominal) for other in (user_X or [])]
    curve = [(th, certify(X, th, nominal).alpha) for th in np.linspace(0.1, math.pi, 6)] if rate_curve else []
    named = "X = 2000 I (Table 3)" if X == tuple(PAPER_X) else f"X = [[{X[0]:g}, {X[1]:g}], [{X[2]:g}, {X[3]:g}]]"

    def summary(c: Certificate) -> dict:
        return {
            "X": list(c.X),
            "domain_abs_theta_b_max": c.theta_max,
            "certified": c.certified,
            "alpha": c.alpha,
            "alpha_bisection_edge": c.alpha_edge,
            "backoff": BACKOFF,
            "solver_status": c.status,
            "P": c.P,
            "alpha_upper_bound": c.alpha_upper,
            "numpy_recheck_min_eigenvalue": c.min_recheck_eigenvalue,
            "exact_check": c.exact,
            "farkas_check": c.farkas,
            # What a verdict on this X would rest on: an INFEASIBLE counts against X only with a proven
            # dual certificate, an OPTIMAL P only once exactly checked.
            "premises": [{"name": p.name, "met": p.met, "detail": p.detail} for p in certificate_premises(c)],
            "message": c.message,
        }

    full_premises = certificate_premises(full)
    if full.certified:
        verdict, domain, basis, premises = HOLDS, "every theta_b (|theta_b| <= pi)", full, full_premises
    elif all(p.met for p in full_premises) and upright.certified:
        verdict, domain, basis = HOLDS_ON_DOMAIN, "|theta_b| <= pi/2", upright
        premises = full_premises + certificate_premises(upright)
    else:
        verdict, domain, basis, premises = FAILS, "none", full, full_premises
    claim = Claim(
        id="observer_lmi",
        statement="The observer error dynamics tau_tilde' = -X M^-1(theta_b) tau_tilde decay uniformly: a common "
        "P > 0 and alpha > 0 with P X M^-1 + (X M^-1)^T P >= 2 alpha P on the domain (cvxpy, Clarabel; "
        "P re-checked exactly in rationals)",
        equation="(11)-(12), (14)-(15)",
        verdict=verdict,
        domain=f"{named}: {domain}, alpha = {basis.alpha:.4g} 1/s "
        f"({1 - BACKOFF:g} x the bisection's edge {basis.alpha_edge:.4g})",
        examples=2 + 1 + len(others) + len(curve),
        evidence={
            "paper_X_all_theta": summary(full),
            "paper_X_upright": summary(upright),
            "bad_X_meets_condition_15": summary(bad),
            "user_X": [summary(c) for c in others],
            "rate_over_domain": [[float(a), float(b)] for a, b in curve],
        },
        # a counterexample only where the failure is definite (no unmet premise), never a solver artefact
        counterexample={"X": list(X), "why": full.message}
        if verdict == FAILS and all(p.met for p in premises)
        else None,
        premises=premises,
    )
    return claim, full, curve
