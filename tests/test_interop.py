"""The FMUs outside our master: the SSP in fmpy's SSP master and in libcosim, libcosim's own master,
fmpy's simulate_fmu on the FMI cross-check artefacts, and a host with nothing but fmpy."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from variants import VARIANT

from mwip_cosim.interop.crosscheck import TOLERANCES, compare, crosscheck
from mwip_cosim.interop.ssp import (
    PARAMETER_FILE,
    PARAMETER_SET,
    export_ssp,
    simulate_ssp_fmpy,
    simulate_ssp_named,
    ssp_experiment,
    ssp_named_parameters,
    ssp_parameter_set,
)
from mwip_cosim.master import CosimError
from mwip_cosim.scenario import CLOSED_LOOP, SYSTEM_NAME, simulate_closed_loop

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def ssp(fmus, tmp_path_factory) -> Path:
    return export_ssp(fmus, tmp_path_factory.mktemp("ssp") / "closed_loop.ssp")


@pytest.fixture(scope="session")
def report(fmus, tmp_path_factory):
    """Every master on the paper's scenario, 30 s at 1 ms (about 25 s)."""
    return crosscheck(fmus, out=tmp_path_factory.mktemp("crosscheck"))


# -- the SSP package ---------------------------------------------------------------------------


def test_ssd_and_ssv_validate_against_the_ssp_1_0_schemas(ssp, fmus):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp), validate=True)  # also reads and validates the referenced .ssv files
    assert ssd.version == "1.0" and ssd.system.name == SYSTEM_NAME
    components = {c.name: c for c in ssd.system.elements}
    assert {n: c.source for n, c in components.items()} == {
        "plant": "resources/MwipPlant.fmu",
        "controller": "resources/TsmcNdoController.fmu",
    }
    with zipfile.ZipFile(ssp) as zf:
        for name, fmu in (("MwipPlant", "MwipPlant.fmu"), ("TsmcNdoController", "TsmcNdoController.fmu")):
            assert zf.read(f"resources/{fmu}") == (fmus / fmu).read_bytes(), name
    connections = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert connections == {(*c.source.split("."), *c.target.split(".")) for c in CLOSED_LOOP}
    assert ssp_experiment(ssp) == (0.0, 30.0, 1e-3)


def test_one_parameter_set_for_the_system_and_the_same_values_on_each_component(ssp):
    """SSP 1.0's form: the system binds one set with hierarchical names; each component carries the same values
    (bare names) in a set of the same name, for importers that read component bindings only (libcosim 0.11)."""
    from fmpy.ssp.ssd import read_ssd, read_ssv

    system = read_ssd(str(ssp)).system
    assert [b.source for b in system.parameterBindings] == [PARAMETER_FILE]
    whole = read_ssv(str(ssp), resource=PARAMETER_FILE)  # validated against the SSV schema
    assert whole.name == PARAMETER_SET
    values = {p.name: p.value for p in whole.parameters}
    copies = {}
    for component in system.elements:
        (binding,) = component.parameterBindings
        (copy,) = binding.parameterValues
        assert copy.name == PARAMETER_SET and binding.source is None
        copies.update({f"{component.name}.{p.name}": p.value for p in copy.parameters})
    assert copies == values


def test_only_connected_inputs_are_connectors(ssp):
    """fmpy 0.3 wires an unconnected input connector to the previous connection's source."""
    from fmpy.ssp.ssd import read_ssd

    plant = next(c for c in read_ssd(str(ssp)).system.elements if c.name == "plant")
    assert [c.name for c in plant.connectors if c.kind == "input"] == ["u"]


def test_bindings_state_every_parameter_and_tie_the_controller_start_to_the_plant(fmus, tmp_path):
    from fmpy import read_model_description

    path = export_ssp(fmus, tmp_path / "x.ssp", parameters={"plant.theta_b0": "-0.05", "controller.phi": 0.1})
    values = {p.name: p.value for p in ssp_parameter_set(path).parameters}
    assert values == ssp_named_parameters(path)
    for component, fmu in (("plant", "MwipPlant.fmu"), ("controller", "TsmcNdoController.fmu")):
        md = read_model_description(str(fmus / fmu))
        assert {f"{component}.{v.name}" for v in md.modelVariables if v.causality == "parameter"} <= set(values)
    assert values["plant.theta_b0"] == -0.05 and values["controller.phi"] == 0.1
    for state in ("theta_w", "omega_w", "theta_b", "omega_b"):  # each controller input starts at x(0)
        assert values[f"controller.{state}"] == values[f"plant.{state}0"]


@pytest.mark.parametrize(
    ("parameters", "message"),
    [
        ({"plant.nope": 1.0}, "has no variable 'nope'"),
        ({"observer.c": 1.0}, "no component 'observer'"),
        ({"plant.theta_b": 1.0}, "it is an output"),
        ({"plant.mb": "heavy"}, "not a valid Real"),
        ({"plant.mb": "nan"}, "not a valid Real"),
    ],
)
def test_bad_bindings_are_refused(fmus, tmp_path, parameters, message):
    with pytest.raises(CosimError, match=message):
        export_ssp(fmus, tmp_path / "x.ssp", parameters=parameters)
    assert not (tmp_path / "x.ssp").exists()


def test_missing_fmus_are_refused(tmp_path):
    with pytest.raises(CosimError, match="build the FMUs first"):
        export_ssp(tmp_path, tmp_path / "x.ssp")


@pytest.fixture(scope="module")
def variant(fmus, tmp_path_factory):
    """The package with ``--set`` values, and our master's run of the same values (the reference)."""
    path = export_ssp(fmus, tmp_path_factory.mktemp("variant") / "variant.ssp", parameters=VARIANT)
    ours = simulate_closed_loop(fmus, parameters=VARIANT)
    assert ours.completed
    return path, ours


def _late(time, theta_b) -> float:
    from mwip_cosim.scenario.metrics import late_max_abs

    return late_max_abs(np.asarray(time), np.asarray(theta_b))


def assert_the_variant_ran(time, v, theta_b, ours) -> None:
    """The controller's values took effect (v is ours, a function of x(0) and Tf only, and 0 after Tf) and
    the late error is within 10 % of our master's on the same variant."""
    time, v = np.asarray(time), np.asarray(v)
    reference = np.interp(time, ours["time"], ours["controller.v"])
    assert np.max(np.abs(v - reference)) <= 1e-9
    tf = VARIANT["controller.Tf"]
    assert np.all(v[time > tf + 1e-9] == 0.0) and np.any(v[time < tf] != 0.0)
    assert abs(_late(time, theta_b) / _late(ours["time"], ours["plant.theta_b"]) - 1) <= 0.10


def test_the_set_values_take_effect_in_fmpy_with_the_packages_parameter_file(variant):
    """The user's call: ``simulate_ssp(path, parameter_set=read_ssv(path, resource=...))``, nothing of ours."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    path, ours = variant
    r = simulate_ssp(
        str(path), stop_time=30.0, step_size=1e-3, parameter_set=read_ssv(str(path), resource=PARAMETER_FILE)
    )
    assert r["plant.theta_b"][0] == pytest.approx(-0.1, abs=1e-4)  # the end of the first step from -0.1
    # fmpy labels a row with the start of the step whose end values it holds.
    assert_the_variant_ran(r["time"] + 1e-3, r["controller.v"], r["plant.theta_b"], ours)


def test_an_engine_applying_one_named_set_runs_the_variant_bit_for_bit(fmus, variant):
    """Only the system's set applied (found first): the variant's run, bit for bit."""
    path, ours = variant
    run = simulate_ssp_named(path)
    assert run.completed
    for name in ("plant.theta_b", "controller.u", "controller.v"):
        assert np.array_equal(run[name], ours[name]), name
    assert_the_variant_ran(run["time"], run["controller.v"], run["plant.theta_b"], ours)
    with pytest.raises(CosimError, match=f"no parameter set named 'plant'.*{PARAMETER_SET}"):
        simulate_ssp_named(path, "plant")


def test_libcosim_applies_the_set_values_of_the_package(variant):
    """libcosim reads component bindings only: the components' copies carry the values there."""
    from mwip_cosim.interop.libcosim import simulate_libcosim_ssp

    path, ours = variant
    r = simulate_libcosim_ssp(path)
    assert r["plant.theta_b"][0] == -0.1
    assert_the_variant_ran(r["time"], r["controller.v"], r["plant.theta_b"], ours)


def test_plain_simulate_ssp_call_runs_the_paper_loop(ssp):
    """A user's bare ``simulate_ssp(file)`` applies no binding; the FMUs' start values are the paper's scenario."""
    from fmpy.ssp.simulation import simulate_ssp

    bare = simulate_ssp(str(ssp), stop_time=2.0, step_size=1e-3)
    bound = simulate_ssp_fmpy(ssp, stop_time=2.0)
    assert np.array_equal(bare["plant.theta_b"][:2000], bound["plant.theta_b"])


# -- three masters -----------------------------------------------------------------------------


def test_every_master_agrees_within_the_stated_tolerances(report):
    assert report.agrees, report.disagreement()
    runs = {r.master: r for r in report.runs}
    assert set(runs) == {
        "mwip-cosim",
        "mwip-cosim (Jacobi)",
        "fmpy-ssp",
        "libcosim",
        "ssp-named-set",
        "container",
        "real-only",
        "zeroed-inputs",
        "zeroed-inputs-jacobi",
    }
    ours = runs["mwip-cosim"].late
    assert 5e-4 < ours < 7e-4  # the paper's loop, h = 1 ms
    assert runs["real-only"].checks["theta_b_all"] == 0.0  # every output read with fmi2GetReal: ours, exactly
    assert runs["ssp-named-set"].checks["theta_b_all"] == 0.0  # the package, one named set: ours, exactly
    for name in ("fmpy-ssp", "libcosim", "container", "real-only", "zeroed-inputs"):
        assert abs(runs[name].late / ours - 1) <= TOLERANCES["late_rel"]
        assert runs[name].checks["theta_b_late"] <= TOLERANCES["theta_b_late"]
    # Reported, not judged: it fails the tolerances, as the docs say it must.
    jacobi = runs["zeroed-inputs-jacobi"]
    assert jacobi.not_judged and not jacobi.failures and jacobi.checks["late_rel"] > 50


def test_libcosim_reproduces_our_jacobi_run_to_rounding(report):
    """Same algorithm, two implementations: libcosim and ``simulate(..., algorithm="jacobi")``."""
    libcosim = next(r for r in report.runs if r.master == "libcosim")
    assert libcosim.checks["vs_our_jacobi"] <= TOLERANCES["same_algorithm"]


def test_crosscheck_writes_its_report(report, tmp_path):
    from mwip_cosim.reporting.crosscheck import write_crosscheck

    write_crosscheck(report, tmp_path)
    data = json.loads((tmp_path / "crosscheck.json").read_text())
    assert data["agrees"] is True and [r["master"] for r in data["runs"]][0] == "mwip-cosim"
    assert "| libcosim | Jacobi |" in (tmp_path / "crosscheck.md").read_text()
    assert (tmp_path / "crosscheck.png").stat().st_size > 10_000


def test_the_crosscheck_catches_a_controller_started_from_zero(fmus, tmp_path):
    """A planted defect: the SSP binds the controller's start to a zero state (what fmpy's zeros would do
    to a controller that latched at its first step). The tolerances must flag it."""
    from mwip_cosim.interop.crosscheck import MasterRun

    bad = export_ssp(fmus, tmp_path / "bad.ssp", parameters={"controller.theta_b": 0.0}, stop_time=10.0)
    result = simulate_ssp_fmpy(bad)
    ours = simulate_closed_loop(fmus, stop_time=10.0)
    signals = ("plant.theta_b", "controller.u")
    ref = MasterRun("mwip-cosim", "Gauss-Seidel", ours["time"][1:], {n: ours[n][1:] for n in signals}, 0.0)
    run = MasterRun("fmpy-ssp", "Jacobi", result["time"], {n: result[n] for n in signals}, 0.0)
    for r in (ref, run):
        r.late = float(np.max(np.abs(r.signals["plant.theta_b"][r.time >= 5.0])))
    compare(ref, run)
    assert run.failures, run.checks


def test_libcosim_loads_our_ssp_with_its_bindings(fmus, tmp_path):
    """libcosim's own SSP loader: components, connections, bindings and the step from the annotation."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    path = export_ssp(fmus, tmp_path / "x.ssp", parameters={"plant.theta_b0": -0.05}, stop_time=1.0)
    execution = CosimExecution.from_ssp_file(str(path))
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index["plant"])}
    observer = CosimObserver.create_time_series(buffer_size=1001)
    execution.add_observer(observer)
    observer.start_time_series(index["plant"], refs["theta_b"], CosimVariableType.REAL)
    assert execution.simulate_until(target_time=10**9)
    _, steps, first = observer.time_series_real_samples(index["plant"], refs["theta_b"], from_step=0, sample_count=2)
    _, _, later = observer.time_series_real_samples(index["plant"], refs["theta_b"], from_step=1, sample_count=1000)
    assert list(steps) == [0] and list(first) == [-0.05]
    ours = simulate_closed_loop(fmus, stop_time=1.0, parameters={"plant.theta_b0": -0.05}, algorithm="jacobi")
    assert np.max(np.abs(np.asarray(later) - ours["plant.theta_b"][1:])) <= TOLERANCES["same_algorithm"]
    del execution, observer


def test_libcosim_reports_an_fmu_error(fmus):
    from mwip_cosim.interop.libcosim import simulate_libcosim
    from mwip_cosim.scenario import closed_loop_fmus

    with pytest.raises(CosimError, match="libcosim"):
        simulate_libcosim(closed_loop_fmus(fmus), CLOSED_LOOP, 0.1, 1e-3, parameters={"plant.mb": -1.0})
    with pytest.raises(CosimError, match="nanoseconds"):
        simulate_libcosim(closed_loop_fmus(fmus), CLOSED_LOOP, 0.1, 1e-10 / 3)


# -- FMI cross-check artefacts -----------------------------------------------------------------


@pytest.fixture(scope="session")
def cross_check_dirs(fmus, tmp_path_factory):
    from mwip_cosim.interop.fmi_cross_check import write_cross_check

    return write_cross_check(fmus, tmp_path_factory.mktemp("xc"))


def test_cross_check_tree_passes_fmpys_vendor_validation(cross_check_dirs):
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    assert [d.name for d in cross_check_dirs] == ["MwipPlant", "TsmcNdoController", "TsmcController", "LqrController"]
    for d in cross_check_dirs:
        assert d.parts[-7:-1] == ("fmus", "2.0", "cs", "linux64", "mwip-cosim", d.parts[-2])
        assert {p.name for p in d.iterdir()} >= {f"{d.name}{s}" for s in (".fmu", "_in.csv", "_ref.csv", "_ref.opt")}
        assert validate_test_fmu(str(d)) == []


@pytest.mark.parametrize("index", range(4))
def test_fmpy_reproduces_each_reference(cross_check_dirs, index):
    """fmpy's simulate_fmu with X_in.csv and X_ref.opt: the rules' signal validation, and bit for bit."""
    from fmpy import simulate_fmu
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import read_csv
    from fmpy.util import read_ref_opt_file

    d = cross_check_dirs[index]
    m = d.name
    opt = read_ref_opt_file(str(d / f"{m}_ref.opt"))
    ref = read_csv(str(d / f"{m}_ref.csv"))
    result = simulate_fmu(
        str(d / f"{m}.fmu"),
        start_time=opt["StartTime"],
        stop_time=opt["StopTime"],
        output_interval=opt["StepSize"],
        input=read_csv(str(d / f"{m}_in.csv")),
        output=list(ref.dtype.names[1:]),
    )
    assert validate_result(result, ref, opt["StartTime"], opt["StopTime"]) is None
    assert np.array_equal(result["time"], ref["time"])
    for name in ref.dtype.names[1:]:
        assert np.array_equal(result[name], ref[name]), name


# -- a portable runtime ------------------------------------------------------------------------

#: What the bundled code may import at run time besides itself: the standard library (its pythonfmu is
#: its own copy, a subpackage, imported relatively).
ALLOWED_IMPORTS = set(sys.stdlib_module_names)


@pytest.mark.parametrize("model", ["MwipPlant", "TsmcNdoController", "TsmcController", "LqrController"])
def test_bundled_code_imports_only_the_standard_library(fmus, model):
    with zipfile.ZipFile(fmus / f"{model}.fmu") as zf:
        sources = {n: zf.read(n).decode() for n in zf.namelist() if n.endswith(".py")}
    bundled = {n.split("/")[1] for n in sources}
    for name, text in sources.items():
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Import):
                roots = {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                roots = {node.module.split(".")[0]}
            else:
                continue
            outside = roots - ALLOWED_IMPORTS - bundled
            assert not outside, f"{name} imports {outside}"


GUARD = """
import builtins, re, runpy, sys
real = builtins.__import__
def guarded(name, globals=None, locals=None, fromlist=(), level=0):
    caller = (globals or {}).get("__name__") or ""
    root = name.split(".")[0]
    if root in ("mwip", "mwip_cosim", "verification"):
        raise ImportError(f"{caller} imports {name}: the host must not need this project")
    fmu_code = re.match(r"mwip_|[A-Z][A-Za-z]+_[0-9a-f]{12}$", caller)
    if root in ("numpy", "scipy") and fmu_code:
        raise ImportError(f"{caller} imports {name} at FMU run time")
    return real(name, globals, locals, fromlist, level)
builtins.__import__ = guarded
sys.argv = [sys.argv[1], *sys.argv[2:]]
try:
    runpy.run_path(sys.argv[0], run_name="__main__")
except SystemExit as exc:
    code = exc.code or 0
else:
    code = 0
sys.exit(code)
"""


def test_a_host_with_only_fmpy_runs_the_loop_without_numpy_in_the_fmus(fmus, tmp_path):
    """The example master under an import guard: no project module anywhere, no numpy inside the FMUs;
    the same trajectory as ``mwip-cosim simulate``, bit for bit."""
    out = tmp_path / "loop.csv"
    args = [
        sys.executable,
        "-c",
        GUARD,
        str(ROOT / "examples" / "closed_loop_fmpy.py"),
        "--fmus",
        str(fmus),
        "--stop-time",
        "6",
        "--output",
        str(out),
    ]
    p = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    data = np.genfromtxt(out, delimiter=",", names=True, deletechars="")
    ours = simulate_closed_loop(fmus, stop_time=6.0)
    for name in ("plant.theta_b", "controller.u"):
        assert np.array_equal(data[name], ours[name]), name
    assert "max|theta_b| over t >= 5 s" in p.stdout


def test_guard_catches_numpy_in_an_fmu(tmp_path):
    """The guard is not vacuous: an FMU-named module that imports numpy is stopped."""
    script = tmp_path / "probe.py"
    (tmp_path / "mwip_probe.py").write_text("import numpy\n")
    script.write_text("import sys; sys.path.insert(0, sys.argv[1]); import mwip_probe\n")
    p = subprocess.run([sys.executable, "-c", GUARD, str(script), str(tmp_path)], capture_output=True, text=True)
    assert p.returncode != 0 and "at FMU run time" in p.stderr
