"""`mwip-cosim paper`: the three controllers, the figures, the metrics and the studies (short horizon)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mwip_cosim.scenario.metrics import trajectory_metrics

pytestmark = pytest.mark.integration


def test_trajectory_metrics_on_a_known_signal():
    t = np.linspace(0.0, 10.0, 10001)
    theta = 0.01 * np.sin(2 * np.pi * t)
    u = np.where(t < 5, 1.0, -1.0)
    m = trajectory_metrics(t, theta, u, np.zeros_like(t), t_from=5.0)
    assert m["late_max_abs_theta_b"] == pytest.approx(0.01, rel=1e-6)
    assert m["IAE_theta_b"] == pytest.approx(10 * 0.01 * 2 / np.pi, rel=1e-5)
    assert m["ISE_theta_b"] == pytest.approx(10 * 0.01**2 / 2, rel=1e-5)
    assert m["RMS_theta_b_late"] == pytest.approx(0.01 / np.sqrt(2), rel=1e-4)
    assert m["TV_u_per_s"] == pytest.approx(2.0 / 10.0)
    assert m["int_u2"] == pytest.approx(10.0, rel=1e-9)


@pytest.mark.slow
def test_paper_study_short(fmus, tmp_path):
    from mwip_cosim.reporting.paper import run_paper

    summary = run_paper(tmp_path, fmus, stop_time=6.0, quiet=True)
    for name in ("fig2_theta_b.png", "fig3_omega_b.png", "fig4_omega_w.png", "fig5_u.png", "fig6_tracking_error.png",
                 "lqr.csv", "tsmc.csv", "tsmc-ndo.csv", "metrics.json", "metrics.md", "step_study.png", "phi_study.png",
                 "README.md", "summary.json"):  # fmt: skip
        assert (tmp_path / name).stat().st_size > 0, name
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics) >= {"lqr", "tsmc", "tsmc-ndo"}
    assert metrics["lqr"]["u0"] == pytest.approx(-167.9356, abs=1e-3)
    study = summary["step_study"]["tsmc-ndo"]
    errors = [r["late_max_abs_theta_b"] for r in study["steps"]]
    assert errors[0] < errors[-1]  # 0.1 ms is more precise than 5 ms
    assert study["largest_stable_step_s"] >= 5e-3
    assert (
        study["smallest_unstable_step_s"] is None or study["smallest_unstable_step_s"] > study["largest_stable_step_s"]
    )
    assert "| `fig6_tracking_error.png` (Fig. 6) |" in (tmp_path / "README.md").read_text()
