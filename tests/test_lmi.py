"""The observer-convergence certificate (verification/lmi.py): OPTIMAL only, backed-off alpha, exact re-check.

The observer is eqs. (13)-(18) of the paper; the certificate is about its error dynamics (11)-(12) with the
gain L = X M^-1 of (14).
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest
import sympy as sp

import verification.lmi as lmi
from mwip.core import NOMINAL, inertia, mass_matrix
from verification.claims import INCONCLUSIVE, Claim
from verification.lmi import BACKOFF, EXACT_PREMISE, PAPER_X, SOLVER_PREMISE, certify, exact_check


@pytest.fixture(scope="module")
def paper_cert():
    return certify(PAPER_X, math.pi)


def _q_min_eig(P, X, alpha, c, mass=mass_matrix):
    """Smallest eigenvalue of P L + L^T P - 2 alpha P at cos theta_b = c, in floats (an independent look)."""
    M = np.array(mass(inertia(NOMINAL), c)).reshape(2, 2)
    L = np.array(X).reshape(2, 2) @ np.linalg.inv(M)
    P = np.array(P)
    return float(np.linalg.eigvalsh(P @ L + L.T @ P - 2 * alpha * P).min())


def test_paper_gain_is_certified_exactly(paper_cert):
    cert = paper_cert
    assert cert.status == cp.OPTIMAL
    assert cert.certified and cert.exact["passed"]
    assert cert.exact["P_positive_definite"] and cert.exact["trace_positive"] and cert.exact["det_positive"]
    assert cert.exact["min_trace"] > 0 and cert.exact["min_det"] > 0
    assert cert.exact["counterexample"] is None
    # the exact range covers cos theta_b in [-1, 1] for |theta_b| <= pi
    assert cert.exact["cos_theta_b_range"] == [-1.0, 1.0]
    # the check is reproducible from the stored P alone
    assert exact_check(PAPER_X, cert.P, cert.alpha, math.pi)["passed"]


def test_backed_off_alpha_is_strictly_below_the_bisection_edge(paper_cert):
    cert = paper_cert
    assert 0 < cert.alpha < cert.alpha_edge <= cert.alpha_upper
    assert cert.alpha == pytest.approx((1 - BACKOFF) * cert.alpha_edge, rel=1e-12)
    # strictly feasible: the independent float check has slack well above rounding, relative to ||P||
    assert cert.min_recheck_eigenvalue > 1e-3


def test_exact_check_rejects_a_p_with_a_negative_eigenvalue(paper_cert):
    P = [[1.0, 0.0], [0.0, -1e-3]]
    result = exact_check(PAPER_X, P, paper_cert.alpha, math.pi)
    assert not result["passed"] and not result["P_positive_definite"]
    flipped = (-np.array(paper_cert.P)).tolist()
    result = exact_check(PAPER_X, flipped, paper_cert.alpha, math.pi)
    assert not result["passed"] and not result["P_positive_definite"]
    assert result["counterexample"] is not None  # -P makes P L + L^T P - 2 alpha P negative definite


def test_exact_check_rejects_too_high_a_rate(paper_cert):
    """Above the slowest eigenvalue of L no P works: the solver's P must fail exactly, with a theta_b."""
    result = exact_check(PAPER_X, paper_cert.P, 1.05 * paper_cert.alpha_upper, math.pi)
    assert not result["passed"]
    cx = result["counterexample"]
    assert cx is not None and 0.0 <= cx["theta_b"] <= math.pi
    assert _q_min_eig(paper_cert.P, PAPER_X, 1.05 * paper_cert.alpha_upper, cx["cos_theta_b"]) < 0


def test_exact_check_finds_a_failure_between_the_endpoints(monkeypatch):
    """A planted model (M21 grows as 1 - c^2) where Q(theta_b) is PSD at both ends of the range but not inside.

    The SDP's endpoint argument rests on F(c) being concave in c, which this model breaks; the exact check
    does not use that argument, so it must find the failure inside.
    """

    def planted(k, c):
        M11, M12, M21, M22 = mass_matrix(k, c)
        return (M11, M12, M21 + 0.5 * k.m22 * (1 - c * c), M22)

    P, alpha = [[1.0, 0.0], [0.0, 1.0]], 19.97
    assert _q_min_eig(P, PAPER_X, alpha, -1.0, planted) > 0  # both ends pass ...
    assert _q_min_eig(P, PAPER_X, alpha, 1.0, planted) > 0
    assert _q_min_eig(P, PAPER_X, alpha, 0.0, planted) < 0  # ... the middle does not
    monkeypatch.setattr(lmi, "mass_matrix", planted)
    result = exact_check(PAPER_X, P, alpha, math.pi)
    assert result["P_positive_definite"] and result["det_M_positive"]
    assert not result["passed"]
    cx = result["counterexample"]
    assert cx is not None and -1.0 < cx["cos_theta_b"] < 1.0
    assert _q_min_eig(P, PAPER_X, alpha, cx["cos_theta_b"], planted) < 0
    # unpatched, the same P and alpha are certified: the failure was the planted model's
    monkeypatch.undo()
    assert exact_check(PAPER_X, P, alpha, math.pi)["passed"]


def test_sign_witness_sees_a_dip_between_grid_points():
    """p = (c - c0)^2 - delta is positive at every point of a 721-point theta_b grid, negative between two."""
    grid = np.linspace(-math.pi, math.pi, 721)
    theta0 = 0.5 * (grid[400] + grid[401])
    c0 = lmi._rational(math.cos(theta0))
    delta = sp.Rational(1, 10**12)
    c = sp.Symbol("c")
    p = sp.Poly((c - c0) ** 2 - delta, c, domain="QQ")
    assert all(p.eval(lmi._rational(math.cos(t))) > 0 for t in grid)
    ok, witness = lmi._sign_witness(p, sp.Integer(-1), sp.Integer(1))
    assert not ok and witness is not None and p.eval(witness) < 0
    assert abs(float(witness) - float(c0)) < 1e-6
    # positive everywhere: certified; touching zero: not certified, and no (false) witness
    assert lmi._sign_witness(sp.Poly(c**2 + 1, c, domain="QQ"), sp.Integer(-1), sp.Integer(1)) == (True, None)
    touching = sp.Poly((2 * c - 1) ** 2, c, domain="QQ")
    assert lmi._sign_witness(touching, sp.Integer(-1), sp.Integer(1)) == (False, None)


def _inaccurate(monkeypatch):
    """Make cvxpy report OPTIMAL_INACCURATE where it found OPTIMAL (after a real solve)."""
    real = cp.Problem.solve

    def solve(self, *args, **kwargs):
        value = real(self, *args, **kwargs)
        if self._status == cp.OPTIMAL:
            self._status = cp.OPTIMAL_INACCURATE
        return value

    monkeypatch.setattr(cp.Problem, "solve", solve)


def _inaccurate_final_solve(monkeypatch):
    """Only the final solve (the one with FINAL_MARGIN) reports OPTIMAL_INACCURATE; the bisection is untouched."""
    real = lmi._solve

    def solve(alpha, X, ends, margin, duals=None):
        scale = float(np.abs(X).max()) * float(np.abs(ends[1]).max())
        if margin < 10 * lmi.BISECTION_MARGIN * scale:
            return real(alpha, X, ends, margin, duals)
        with monkeypatch.context() as m:
            _inaccurate(m)
            return real(alpha, X, ends, margin, duals)

    monkeypatch.setattr(lmi, "_solve", solve)


def test_inaccurate_final_solve_is_no_certificate(monkeypatch):
    _inaccurate_final_solve(monkeypatch)
    cert = certify(PAPER_X, math.pi)
    assert cert.alpha_edge > 0  # the bisection's solves were OPTIMAL ...
    assert cert.status == cp.OPTIMAL_INACCURATE and not cert.certified  # ... the final one was not
    assert cert.P == [] and "not OPTIMAL" in cert.message
    premises = lmi.certificate_premises(cert)
    unmet = [p for p in premises if not p.met]
    assert [p.name for p in unmet] == [SOLVER_PREMISE] and "optimal_inaccurate" in unmet[0].detail
    claim = Claim(id="t", statement="", equation="", verdict="holds", domain="", examples=1, premises=premises)
    assert claim.verdict == INCONCLUSIVE and "optimal_inaccurate" in claim.reason


def test_inaccurate_solver_makes_the_claim_inconclusive(monkeypatch):
    _inaccurate(monkeypatch)
    claim, cert, _ = lmi.claim_observer_lmi()
    assert not cert.certified and cert.status == cp.OPTIMAL_INACCURATE
    assert claim.id == "observer_lmi"
    assert claim.verdict == INCONCLUSIVE
    assert SOLVER_PREMISE in claim.reason and "optimal_inaccurate" in claim.reason
    assert claim.counterexample is None  # a solver artefact is not a counterexample


def test_claim_premises_are_met_for_the_paper_gain(paper_cert):
    names = {p.name: p.met for p in lmi.certificate_premises(paper_cert)}
    assert names == {SOLVER_PREMISE: True, EXACT_PREMISE: True}


def test_observer_convergence_on_an_uncertified_solve_is_inconclusive_not_a_finding(monkeypatch):
    """Without an OPTIMAL certificate the convergence claim has no rate to test: inconclusive, not fails."""
    from verification.profiles import Profile
    from verification.simulation import claim_observer_convergence, paper_run

    _inaccurate_final_solve(monkeypatch)
    cert = lmi.certify(lmi.PAPER_X, math.pi)
    assert not cert.certified
    claim = claim_observer_convergence(
        cert, Profile("q", max_examples=1, simulations=1, box_samples=1), 1, paper_run(t_end=2.0)
    )
    assert claim.verdict == "inconclusive" and "OPTIMAL" in claim.reason


#: A gain whose L = X M^-1 has eigenvalues with positive real parts on the whole range (alpha_upper > 0), yet
#: no common P: found by a random search, the solver says INFEASIBLE at alpha = 0.
NO_COMMON_P = (153.77713897352442, -2105.711859775725, 2789.8064638784144, -590.1826566688951)


def _ends(theta_max=math.pi):
    return [lmi._matrices(NOMINAL, math.cos(theta_max)), lmi._matrices(NOMINAL, 1.0)]


def test_infeasible_counts_only_with_its_dual_certificate_proven():
    cert = certify(NO_COMMON_P, math.pi)
    assert cert.alpha_upper > 0 and cert.status == cp.INFEASIBLE and not cert.certified
    assert cert.farkas["passed"] and "proven" in cert.message
    premises = lmi.certificate_premises(cert)
    assert [(p.name, p.met) for p in premises] == [(lmi.FARKAS_PREMISE, True)]


def test_a_tampered_infeasibility_certificate_fails_the_farkas_check():
    X = np.array(NO_COMMON_P).reshape(2, 2)
    ends, margin = _ends(), 1e-3
    duals: dict = {}
    assert lmi._solve(0.0, X, ends, margin, duals)[1] == cp.INFEASIBLE
    assert lmi.farkas_check(NO_COMMON_P, 0.0, ends, margin, duals)["passed"]
    flipped = {"Z": [-np.asarray(z) for z in duals["Z"]]}  # not PSD
    assert not lmi.farkas_check(NO_COMMON_P, 0.0, ends, margin, flipped)["passed"]
    swapped = {"Z": [np.asarray(duals["Z"][0]) * 50.0, np.asarray(duals["Z"][1])]}  # W = -sum F*(Z) no longer PSD
    assert not lmi.farkas_check(NO_COMMON_P, 0.0, ends, margin, swapped)["passed"]
    assert not lmi.farkas_check(NO_COMMON_P, 0.0, ends, margin, {})["passed"]


@pytest.mark.parametrize("seed", range(20))
def test_no_dual_proves_a_feasible_lmi_infeasible(paper_cert, seed):
    """Soundness: for the paper's X a P exists, so no Z may pass; random PSD Z of every scale are tried."""
    rng = np.random.default_rng(seed)
    zs = []
    for _ in range(2):
        B = rng.normal(size=(2, 2)) * 10.0 ** rng.uniform(-6, 6)
        zs.append(B @ B.T)
    result = lmi.farkas_check(PAPER_X, 0.0, _ends(), 1e-3, {"Z": zs})
    assert not result["passed"], result
    assert result["Z_psd"]  # the Z were PSD: what fails is W = -sum F*(Z) >= 0
