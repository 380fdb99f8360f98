"""The continuous-time reference is converged: the same integrator at 100x tighter tolerances agrees with it."""

from __future__ import annotations

import numpy as np
import pytest

from mwip_cosim.reference.continuous import simulate_reference


@pytest.mark.slow
def test_reference_is_converged():
    t = np.linspace(0.0, 3.0, 301)
    a = simulate_reference(t)
    b = simulate_reference(t, rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(a.columns["theta_b"] - b.columns["theta_b"])) < 1e-8
    assert np.max(np.abs(a.columns["u"] - b.columns["u"])) < 1e-5


def test_reference_starts_on_the_surface(paper_reference):
    """S(0) = 0 by the cubic (33), and S stays inside the boundary layer phi = 0.05."""
    S = paper_reference.columns["S"]
    assert S[0] == 0.0
    assert np.max(np.abs(S)) < 0.05
