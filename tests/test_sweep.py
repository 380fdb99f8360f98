"""The Monte Carlo sweep on dask: a 2-worker LocalCluster, resumption, determinism, falls and errors as results."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mwip_cosim.master import CosimError
from mwip_cosim.reporting.sweep import write_report
from mwip_cosim.scenario.box import DEFAULT_BOX, draw_samples, parse_box
from mwip_cosim.studies.sweep import sweep

pytestmark = pytest.mark.integration


def test_samples_are_deterministic_inside_the_box_and_a_prefix_of_a_larger_sweep():
    a, b = draw_samples(8, seed=3), draw_samples(8, seed=3)
    assert a == b
    assert draw_samples(8, seed=4) != a
    assert draw_samples(12, seed=3)[:8] == a  # what lets a resumed sweep ask for more
    for s in a:
        for name, (_, low, high, _) in DEFAULT_BOX.items():
            assert low <= s[name] <= high, name
    assert math.isclose(DEFAULT_BOX["mb"][1], 0.8 * 210.6) and math.isclose(DEFAULT_BOX["mb"][2], 1.2 * 310.6)


@pytest.mark.parametrize("text", ["nope=1:2", "mb=3:1", "mb=1", "mb=a:b"])
def test_bad_box_is_refused(text):
    with pytest.raises(CosimError):
        parse_box(text)


def test_sweep_on_two_workers_then_resumed(fmus, tmp_path):
    out = tmp_path / "sweep"
    table = sweep(fmus, out, 3, seed=1, stop_time=1.0, workers=2)
    first = pd.read_parquet(table)
    assert len(first) == 3 and first["success"].all()
    assert first["worker"].str.startswith("tcp://").all()
    assert {
        "mb",
        "Ib",
        "l",
        "tau_ex_amplitude",
        "tau_ex_omega",
        "theta_b0",
        "t_fall",
        "late_max_abs_theta_b",
        "sup_abs_tau_tilde_d1",
        "max_abs_u",
        "tv_u",
        "wall_time",
        "worker",
    } <= set(first.columns)
    again = pd.read_parquet(sweep(fmus, out, 5, seed=1, stop_time=1.0, workers=2))
    assert len(again) == 5
    kept = again[again["sample"] < 3].reset_index(drop=True)
    assert np.array_equal(kept["wall_time"], first["wall_time"])  # not run again
    write_report(again, out)
    assert (out / "report.md").read_text().startswith("# Robustness sweep: 5 samples")
    with pytest.raises(CosimError, match="other settings"):
        sweep(fmus, out, 5, seed=2, stop_time=1.0, workers=2)


def test_a_fall_and_an_fmu_error_are_recorded_as_results(fmus, tmp_path):
    fall = sweep(fmus, tmp_path / "fall", 2, stop_time=1.0, workers=1, box=parse_box("tau_ex_amplitude=1e6:1e6"))
    rows = pd.read_parquet(fall)
    assert (~rows["success"]).all() and rows["t_fall"].between(0.0, 1.0).all()
    bad = pd.read_parquet(sweep(fmus, tmp_path / "bad", 1, stop_time=1.0, workers=1, box=parse_box("mb=-5:-5")))
    assert not bad["success"][0] and "parameter mb = -5.0 is out of range" in bad["error"][0]
