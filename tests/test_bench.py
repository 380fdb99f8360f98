"""The benchmark harness runs and reports every measurement (a smoke test: nothing here is timed)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from mwip_cosim.reporting.bench import run_bench
from mwip_cosim.studies.bench import (
    C_HOST_CALLS,
    GOALS,
    RUNTIMES,
    STOCK_EXIT_ABORTS,
    c_host_bench,
    c_host_fmus,
    run_c_host,
    stepping_against,
    written_after,
)
from mwip_cosim.studies.step_cost import LAYERS

pytestmark = pytest.mark.integration


def _check_c_host(section: dict) -> None:
    """Finite numbers for both runtimes; exit status 0, or a recorded abort at exit for the stock runtime."""
    for key, _ in RUNTIMES:
        calls, loop = section["calls"][key], section["loop"][key]
        assert all(math.isfinite(calls[k]) and calls[k] > 0 for k, _ in C_HOST_CALLS)
        assert math.isfinite(loop["wall_s"]) and loop["wall_s"] > 0
        assert all(math.isfinite(loop[k]) for k in ("late_max_abs_theta_b", "theta_b_end"))
        allowed = {0, *STOCK_EXIT_ABORTS} if key == "stock" else {0}
        assert set(calls["exit_statuses"]) | set(loop["exit_statuses"]) <= allowed


def test_bench_measures_every_master_and_writes_its_report(fmus, tmp_path):
    report = run_bench(fmus, tmp_path, repeats=1, stop_time=0.3, step=1e-3, sweep_samples=4, sweep_stop_time=0.5)
    assert set(report["results"]) == {
        "mwip-cosim",
        "raw ctypes loop, same FMUs",
        "raw ctypes loop, trivial FMUs",
        "fmpy simulate_ssp",
        "libcosim",
        "libcosim, worker threads",
        "in-process loop, no FMI",
        "C host loop, our runtime",
        "C host loop, stock runtime preloaded",
        "Python slaves called directly, same FMUs",
        "core objects, same FMUs",
        "Python slaves called directly, trivial FMUs",
    }
    assert all(r["median_s"] > 0 for r in report["results"].values())
    assert [g["against"] for g in report["goals"]] == [g[1] for g in GOALS]
    assert all(math.isfinite(g.get("ratio", g.get("value"))) for g in report["goals"])
    _check_c_host(report["c_host"])
    loops = report["c_host"]["loop"]
    assert loops["ours"]["theta_b_end"] == pytest.approx(loops["stock"]["theta_b_end"], rel=1e-12, abs=0)
    assert [r["pairs"] for r in report["scaling"]["pairs"]] == [1, 2, 4, 8]
    eff = report["sweep_efficiency"]
    assert set(eff["wall_s"]) == {"1", "2"} and eff["failed"] == 0 and 0 < eff["efficiency"] < 1.5
    assert json.loads((tmp_path / "bench.json").read_text())["steps"] == 300
    md = (tmp_path / "bench.md").read_text()
    assert "| mwip-cosim |" in md
    assert "| C host fmi2DoStep, our runtime: ≤ 1.5 µs per call |" in md
    assert "| fmi2GetReal of 4 |" in md and "| stock runtime preloaded |" in md
    assert "The sweep's parallel efficiency: 4 samples of 0.5 s" in md
    assert (tmp_path / "bench.png").stat().st_size > 10_000
    # The split: every master's layers add up to its total; the trivial FMUs have no math.
    split = report["analysis"]["split_us_per_step"]
    assert set(split) >= {"mwip-cosim", "fmpy simulate_ssp", "libcosim", "raw ctypes loop, trivial FMUs"}
    for name, row in split.items():
        layers = [row[k] for k in LAYERS if row[k] is not None]
        assert sum(layers) == pytest.approx(row["total"], rel=1e-9), name
    assert split["raw ctypes loop, trivial FMUs"]["math"] is None
    assert all(math.isfinite(split["mwip-cosim"][k]) for k in LAYERS)  # values: a measurement, not judged
    assert "| master | math | adapters | bridge | master | total |" in md
    # The integrator study, short: both rules near the fine run, the FMU's own plant step timed.
    study = report["integrator"]
    assert study["RK4"]["max_abs_dtheta_b"] < study["RK3"]["max_abs_dtheta_b"] < 1e-6
    assert study["fmu_rk4_us_per_plant_step"] > 0 and math.isfinite(study["rk3_saving_us_in_fmu"])
    assert "| RK3 |" in md and "Kutta's RK3" in md
    assert report["stepping"] == {} and "Speedup of the stepping" not in md


def test_stepping_against_another_build_times_both_processes(fmus, tmp_path):
    """Our own CLI as the 'other' build: both processes run twice each and are timed from their result files.

    Nothing is judged on the times (a measurement, not a timed test): only that each run wrote its file
    and exited cleanly, and that the figures are there.
    """
    cli = Path(sys.executable).with_name("mwip-cosim")
    result = stepping_against(cli, fmus, fmus, 1, 0.2, 1e-3, tmp_path)
    for key in ("ours", "ours, CSV in-process", "other"):
        assert result[key]["exit_statuses"] == [0, 0]
        assert all(0 < x < 300 for x in (*result[key]["long_s"], *result[key]["short_s"]))
    assert result["ours"]["command"].endswith("-m mwip_cosim.cli simulate")
    assert result["ours, CSV in-process"]["command"].startswith("MWIP_COSIM_CSV_HELPER=0 ")
    assert result["other"]["command"] == f"{cli} simulate"
    ours, other = result["ours"]["stepping_s"], result["other"]["stepping_s"]
    assert result["speedup"] == (other / ours if ours > 0 else pytest.approx(math.nan, nan_ok=True))
    assert result["goal"] == 1.1 and result["met"] == (result["ratio"] <= 1.1)


def test_a_process_that_writes_no_result_file_is_an_error(tmp_path):
    with pytest.raises(RuntimeError, match="wrote no"):
        written_after([sys.executable, "-c", "import sys; sys.exit(3)"], tmp_path / "none.csv")


@pytest.fixture(scope="module")
def c_host_section(fmus, tmp_path_factory) -> dict:
    """One C-host bench, past 5 s (where the late error starts), with our FMUs standing for another build too.

    Built once for the tests below: the stock FMUs and the donated binary take most of its time.
    """
    tmp = tmp_path_factory.mktemp("c_host_bench")
    section = c_host_bench(
        c_host_fmus(fmus, tmp / "built", other_fmus=fmus),
        tmp / "c_host",
        repeats=1,
        stop_time=6.0,
        step=1e-3,
        calls=1000,
    )
    _check_c_host(section)
    return section


def test_c_host_late_errors_of_both_runtimes_agree(c_host_section):
    """Past 5 s, our runtime and the stock one compute the same loop."""
    section = c_host_section
    ours_loop, stock_loop = section["loop"]["ours"], section["loop"]["stock"]
    assert ours_loop["late_max_abs_theta_b"] > 0
    for name in ("late_max_abs_theta_b", "theta_b_end"):
        assert ours_loop[name] == pytest.approx(stock_loop[name], rel=1e-12, abs=0)
        assert section[f"{name}_relative_difference"] <= 1e-12


def test_a_stock_run_that_aborts_at_exit_after_complete_output_is_recorded(tmp_path):
    """The stock runtime may abort at process exit (heap corruption in its destructor): kept, with its status."""
    host = tmp_path / "fake_host"
    host.write_text("#!/bin/sh\necho getReal4_us=8.0\necho setReal1_us=7.5\necho doStep_us=7.0\nkill -ABRT $$\n")
    host.chmod(0o755)
    keys = tuple(k for k, _ in C_HOST_CALLS)
    values, status = run_c_host(host, ["calls", "PLANT", "10"], True, keys)
    assert status in STOCK_EXIT_ABORTS and values == {"getReal4_us": 8.0, "setReal1_us": 7.5, "doStep_us": 7.0}
    with pytest.raises(RuntimeError, match="exited with"):
        run_c_host(host, ["calls", "PLANT", "10"], False, keys)  # our runtime: an abort is a failure


def test_c_host_runs_another_builds_runtime_beside_ours(c_host_section):
    """``bench --against`` in the C host: the other build's FMUs for the loop, its binary in our trivial plant.

    Our own FMUs stand for the other build here: both loops compute the same trajectory, the trivial plant
    with the donated binary answers every call (the ratios are a measurement, not asserted here).
    """
    section = c_host_section
    other, ours = section["loop"]["other"], section["loop"]["ours"]
    assert set(section["calls"]["other"]["exit_statuses"]) | set(other["exit_statuses"]) == {0}
    assert all(section["calls"]["other"][k] > 0 for k, _ in C_HOST_CALLS)
    assert (other["late_max_abs_theta_b"], other["theta_b_end"]) == (ours["late_max_abs_theta_b"], ours["theta_b_end"])


def test_with_binary_of_replaces_only_the_linux_binary(fmus, tmp_path):
    import zipfile

    from mwip_cosim.studies.bench import with_binary_of

    donor = fmus / "TsmcNdoController.fmu"
    out = with_binary_of(fmus / "MwipPlant.fmu", donor, tmp_path / "MwipPlant.fmu")
    with zipfile.ZipFile(fmus / "MwipPlant.fmu") as a, zipfile.ZipFile(out) as b, zipfile.ZipFile(donor) as d:
        assert a.namelist() == b.namelist()
        for name in a.namelist():
            expected = (
                d.read("binaries/linux64/TsmcNdoController.so")
                if name == "binaries/linux64/MwipPlant.so"
                else a.read(name)
            )
            assert b.read(name) == expected, name
