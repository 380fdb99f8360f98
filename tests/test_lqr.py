"""The LQR baseline's linearisation, gain and the inverse problem (which Q, R give the paper's K?)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from mwip.core import NOMINAL, TRUE, accelerations, inertia
from mwip_cosim.studies.lqr import PAPER_K, find_weights, linearize, lqr_gain, return_difference_min


@pytest.mark.parametrize("params", [NOMINAL, TRUE], ids=["nominal", "true"])
def test_linearization_matches_finite_differences(params):
    """A and B against central differences of the nonlinear eq. (4) at the upright rest state."""
    k = inertia(params)
    A, B = linearize(params)

    def f(x, u):
        omega_w, theta_b, omega_b = x
        aw, ab = accelerations(k, params.Dw, params.Db, theta_b, omega_w, omega_b, u)
        return np.array([aw, omega_b, ab])

    eps = 1e-6
    A_fd = np.column_stack([(f(eps * e, 0.0) - f(-eps * e, 0.0)) / (2 * eps) for e in np.eye(3)])
    B_fd = ((f(np.zeros(3), eps) - f(np.zeros(3), -eps)) / (2 * eps)).reshape(3, 1)
    assert np.allclose(A, A_fd, rtol=1e-7, atol=1e-8)
    assert np.allclose(B, B_fd, rtol=1e-7, atol=1e-10)


def test_lqr_gain_solves_the_riccati_equation():
    """K = R^-1 B^T P with A^T P + P A - P B R^-1 B^T P + Q = 0 (residual, not golden numbers)."""
    Q, R = np.diag([1.0, 100.0, 10.0]), 0.5
    K = lqr_gain(np.diag(Q), R)
    A, B = linearize()
    P = scipy.linalg.solve_continuous_are(A, B, Q, np.array([[R]]))
    assert np.allclose(A.T @ P + P @ A - P @ B @ B.T @ P / R + Q, 0.0, atol=1e-6 * np.abs(P).max())
    assert np.allclose(K, (B.T @ P / R).ravel(), rtol=1e-8)
    assert np.all(np.linalg.eigvals(A - B @ K.reshape(1, 3)).real < 0)


def test_inverse_problem_recovers_a_known_lqr_gain():
    """The search works: for a gain that is LQR-optimal, it finds weights reproducing it."""
    K = lqr_gain([3.0, 2000.0, 50.0], 1.0)
    assert return_difference_min(K) >= 1.0 - 1e-6  # Kalman's condition holds for an optimal gain
    found = find_weights(K)
    assert found.relative_error < 1e-3


def test_paper_gain_is_not_lqr_optimal_on_this_model(capsys):
    """Report: the paper's K violates Kalman's return-difference condition, so no Q >= 0, R > 0 gives it.

    (For single-input LQR, |1 + K (jwI - A)^-1 B| >= 1 at every frequency; the paper's K dips to about
    0.48 on the nominal model and 0.37 on the true one. The paper may have used another model or state.)
    """
    for name, params in (("nominal", NOMINAL), ("true", TRUE)):
        rd = return_difference_min(PAPER_K, params)
        found = find_weights(PAPER_K, params)
        print(
            f"{name}: min |1 + L(jw)| = {rd:.3f}; best diagonal Q = {found.Q}, R = 1 -> K = {found.K}, "
            f"max relative error {found.relative_error:.1%}"
        )
        assert rd < 1.0
        assert found.relative_error > 0.05
    A, B = linearize()
    assert np.all(np.linalg.eigvals(A - B @ PAPER_K.reshape(1, 3)).real < 0)  # it does stabilise
