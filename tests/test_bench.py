"""The benchmark harness runs and reports every measurement (a smoke test: nothing here is timed)."""

from __future__ import annotations

import json

import pytest

from mwip_cosim.bench import GOALS, run_bench

pytestmark = pytest.mark.integration


def test_bench_measures_every_master_and_writes_its_report(fmus, tmp_path):
    report = run_bench(fmus, tmp_path, repeats=1, stop_time=0.3, step=1e-3)
    assert set(report["results"]) == {
        "mwip-cosim",
        "raw ctypes loop, same FMUs",
        "raw ctypes loop, trivial FMUs",
        "fmpy simulate_ssp",
        "libcosim",
        "libcosim, worker threads",
        "in-process loop, no FMI",
    }
    assert all(r["median_s"] > 0 for r in report["results"].values())
    assert [g["against"] for g in report["goals"]] == [g[1] for g in GOALS]
    assert [r["pairs"] for r in report["scaling"]["pairs"]] == [1, 2, 4, 8]
    assert json.loads((tmp_path / "bench.json").read_text())["steps"] == 300
    assert "| mwip-cosim |" in (tmp_path / "bench.md").read_text()
    assert (tmp_path / "bench.png").stat().st_size > 10_000
