"""Masters that initialize as other tools do (mwip_cosim.interop.peers): the loop must not depend on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mwip_cosim.interop.peers import PEERS, simulate_peer
from mwip_cosim.master import CosimError
from mwip_cosim.scenario.metrics import late_max_abs

pytestmark = pytest.mark.integration


def test_a_master_that_writes_zeros_before_initialization_gets_our_late_error(fmus, paper_cosim):
    """Gauss-Seidel, plant first, zeros before initialization: within 10 % of our master (the issue's bound)."""
    ours = late_max_abs(paper_cosim["time"], paper_cosim["plant.theta_b"])
    peer = simulate_peer(fmus, "zeroed-inputs")
    late = late_max_abs(peer["time"], peer["plant.theta_b"])
    assert abs(late / ours - 1) < 0.10, (late, ours)
    assert abs(late / ours - 1) < 1e-3  # measured: +0.007 %


def test_a_master_that_reads_every_output_as_real_gets_our_trajectory(fmus, paper_cosim):
    """fmi2GetReal on every output, the fall flag too (a Boolean once made the first read fail): ours, exactly."""
    peer = simulate_peer(fmus, "real-only")
    for name in ("plant.theta_b", "plant.omega_w", "controller.u"):
        assert np.array_equal(peer[name], paper_cosim[name][1:]), name


def test_jacobi_with_zeros_is_as_good_as_its_first_sample(fmus, paper_cosim):
    """Its first step sees zeros: the controller designs from x(0) = 0. Upright, but far from our error."""
    ours = late_max_abs(paper_cosim["time"], paper_cosim["plant.theta_b"])
    peer = simulate_peer(fmus, "zeroed-inputs-jacobi")
    assert np.abs(peer["plant.theta_b"]).max() < math.pi / 2
    assert late_max_abs(peer["time"], peer["plant.theta_b"]) > 50 * ours  # the docs say 144x


def test_unknown_behaviour_is_refused(fmus):
    with pytest.raises(CosimError, match="choose one of " + ", ".join(PEERS)):
        simulate_peer(fmus, "telepathic")
