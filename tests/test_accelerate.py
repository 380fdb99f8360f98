"""The FMUs' compiled core (``mwip_cosim.build.accelerate``): there, used, and bit-identical to the sources.

The compiled modules and the pure-Python ones are compared three ways: function by function on
random arguments (results and exceptions), the core objects stepped side by side, and whole
co-simulations of FMUs built both ways (every recorded column, every row). A planted defect, the
fused multiply-add that ``-ffp-contract=off`` forbids, makes the co-simulation check fail. Other
Pythons, which run the bundled sources beside the compiled modules, are compared with the build
interpreter in ``tests/test_python_versions.py``.
"""

from __future__ import annotations

import importlib
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from variants import VARIANT

import mwip.core.components as pure_components
import mwip.core.control as pure_control
import mwip.core.model as pure_model
import mwip.core.observer as pure_observer
import mwip.core.params as pure_params
import mwip.core.surface as pure_surface
from mwip_cosim.build import accelerate, build_fmus, fmu_tag
from mwip_cosim.build.accelerate import COMPILED_MODULES, ENVIRONMENT, accelerator_mode, extension_suffix
from mwip_cosim.build.fmus import load_entry_module
from mwip_cosim.master.instance import runtime_entries
from mwip_cosim.scenario import simulate_closed_loop

pytestmark = pytest.mark.integration

SUFFIX = extension_suffix()


def _package(fmu: Path) -> str:
    return f"mwip_{fmu.stem.lower()}_{fmu_tag(fmu)}"


def test_the_build_compiles_here():
    """Premise of this file: the test extras install mypy, so the suite's FMUs carry the compiled core."""
    assert accelerator_mode().startswith("mypyc "), accelerator_mode()


def test_every_fmu_carries_the_compiled_core_and_its_sources(fmus):
    """Each compiled module beside its source, one shared library per FMU, and the FMU's page says so."""
    libraries = set()
    for fmu in sorted(fmus.glob("*.fmu")):
        package = _package(fmu)
        with zipfile.ZipFile(fmu) as zf:
            names = set(zf.namelist())
            page = zf.read("documentation/index.html").decode()
        for module in COMPILED_MODULES:
            assert f"resources/{package}/{module}{SUFFIX}" in names, (fmu.name, module)
            assert f"resources/{package}/{module}.py" in names, (fmu.name, module)
        # The library is a module of the package (found through it, not through sys.path): no other one.
        shared = [n for n in names if n.endswith(f"__mypyc{SUFFIX}")]
        assert shared == [f"resources/{package}/{accelerate.LIBRARY}__mypyc{SUFFIX}"], (fmu.name, shared)
        libraries.add(shared[0])
        assert f"mypyc-compiled mwip.core for the Python whose extensions end in {SUFFIX}" in page
    assert len(libraries) == 4  # one compile per FMU: no two FMUs share a library name


RUN_AND_REPORT = """
import sys
from mwip_cosim.scenario import simulate_closed_loop
result = simulate_closed_loop(sys.argv[1], "tsmc-ndo", stop_time=0.01)
assert result.completed, result.message
for name in sys.argv[2:]:
    print(sys.modules[name].__file__)
"""


def test_the_fmus_run_the_compiled_core(fmus):
    """After a run through the FMUs' binaries (in a process of its own), the core modules loaded are compiled."""
    names = [
        f"{_package(fmus / f'{model}.fmu')}.{module.replace('/', '.')}"
        for model in ("MwipPlant", "TsmcNdoController")
        for module in COMPILED_MODULES
    ]
    p = subprocess.run([sys.executable, "-c", RUN_AND_REPORT, str(fmus), *names], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-3000:]
    files = p.stdout.split()
    assert len(files) == len(names) and all(f.endswith(SUFFIX) for f in files), files


@pytest.fixture(scope="module")
def compiled(unpacked):
    """The compiled core modules of the plant FMU, imported from its resources as its runtime imports them."""
    resources = unpacked["MwipPlant"] / "resources"
    package = next(p.name for p in resources.iterdir() if p.is_dir() and p.name.startswith("mwip_mwipplant_"))
    load_entry_module(resources, runtime_entries(unpacked["MwipPlant"])["module"])  # it loads the package
    modules = {name: importlib.import_module(f"{package}.core.{name}") for name in ("model", "observer", "control")}
    modules |= {name: importlib.import_module(f"{package}.core.{name}") for name in ("surface", "params")}
    modules["components"] = importlib.import_module(f"{package}.core.components")
    for module in modules.values():
        assert module.__file__.endswith(SUFFIX), module.__file__  # premise: these are compiled
    return modules


def _outcome(function, *args):
    """The exact result (reprs: -0.0 and every bit count) or the exception's type."""
    try:
        return repr(function(*args))
    except Exception as exc:  # the same exception is part of the identity
        return type(exc).__name__


reals = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)
angles = st.floats(min_value=-3.2, max_value=3.2, allow_nan=False)
extremes = st.sampled_from([0.0, -0.0, 1e-300, -1e300, math.inf, -math.inf, math.nan, 1.5707963267948966])
values = reals | extremes
steps = st.floats(min_value=1e-5, max_value=0.05)


def _inertias(compiled, mb: float, l: float):  # noqa: E741 - the paper's symbol
    """The same model as each side's own objects: compiled functions get the compiled classes."""
    changes = {"mb": mb, "l": l}
    return (
        pure_params.inertia(pure_params.TRUE.replace(**changes)),
        compiled["params"].inertia(compiled["params"].TRUE.replace(**changes)),
    )


@given(mb=st.floats(100.0, 500.0), l=st.floats(0.1, 0.6), theta_b=values, omega_w=values, omega_b=values, u=values)
def test_the_plant_functions_are_bit_identical(compiled, mb, l, theta_b, omega_w, omega_b, u):  # noqa: E741
    """Eq. (4): the accelerations, one RK4 step and a communication step with falls, bit for bit."""
    k_pure, k_fast = _inertias(compiled, mb, l)
    state = (0.3, omega_w, theta_b, omega_b)
    disturbance = (100.0, 2.0, math.pi / 2, u)
    for name, args in (
        ("accelerations", (4.0, 0.1, theta_b, omega_w, omega_b, u)),
        ("rk4_step", (4.0, 0.1, 0.25, state, 1e-3, u, disturbance)),
        ("plant_advance", (4.0, 0.1, 0.25, state, 5e-3, u, disturbance, 1e-3)),
    ):
        assert _outcome(getattr(pure_model, name), k_pure, *args) == _outcome(
            getattr(compiled["model"], name), k_fast, *args
        ), name


@given(
    mb=st.floats(100.0, 500.0),
    l=st.floats(0.1, 0.6),
    s0=st.tuples(angles, reals, reals),
    s1=st.tuples(angles, reals, reals),
    u=values,
    z0=st.tuples(reals, reals),
    h=steps,
    reference=st.tuples(reals, reals, reals),
    phi=st.sampled_from([0.0, 0.05, 0.5]),
)
def test_the_controller_functions_are_bit_identical(compiled, mb, l, s0, s1, u, z0, h, reference, phi):  # noqa: E741
    """Eqs. (13)-(34): the observer step, both sliding-mode laws, the cubic and LQR, bit for bit."""
    k_pure, k_fast = _inertias(compiled, mb, l)
    X = (2000.0, 10.0, -5.0, 2000.0)
    theta_b, omega_w, omega_b = s1
    cases = (
        ("observer", "observer_trapezoid_step", (X, s0, s1, u, z0, h)),
        ("control", "tsmc_ndo_torque", (theta_b, omega_b, reference, z0, 3.0, 3.0, 1.0, 1.0, phi)),
        ("control", "tsmc_torque", (theta_b, omega_b, reference, 3.0, 0.7, 0.3, 3.0, phi)),
    )
    for module, name, args in cases:
        pure = getattr({"observer": pure_observer, "control": pure_control}[module], name)
        assert _outcome(pure, k_pure, *args) == _outcome(getattr(compiled[module], name), k_fast, *args), name
    K = (-43.141, -962.2, -255.2)
    assert _outcome(pure_control.lqr_torque, K, *s1) == _outcome(compiled["control"].lqr_torque, K, *s1)
    for Tf in (0.0, h, 1.0):
        a = _outcome(pure_surface.cubic_coefficients, theta_b, omega_b, Tf)
        assert a == _outcome(compiled["surface"].cubic_coefficients, theta_b, omega_b, Tf)
        c = pure_surface.cubic_coefficients(theta_b, omega_b, Tf)
        assert _outcome(pure_surface.reference_trajectory, h, c, Tf) == _outcome(
            compiled["surface"].reference_trajectory, h, c, Tf
        )


@given(theta_b0=st.floats(-1.4, 1.4), omega_b0=st.floats(-3.0, 3.0), tau_ext=st.floats(-300.0, 300.0), h=steps)
def test_the_core_objects_step_bit_identically(compiled, theta_b0, omega_b0, tau_ext, h):
    """The plant and the TSMC-NDO objects of both sides in their own closed loops, 200 steps, every output."""
    loops = []
    for components, params in ((pure_components, pure_params), (compiled["components"], compiled["params"])):
        x0 = (0.0, 0.0, theta_b0, omega_b0)
        plant = components.PlantModel(params.TRUE, x0, params.PAPER_DISTURBANCE, 1e-3)
        controller = components.TsmcNdoController(params.NOMINAL, params.TSMC_NDO_GAINS, 0.0, x0)
        controller.start()
        rows = []
        for k in range(200):
            u = controller.outputs()[0]
            rows.append(repr((plant.outputs(), controller.outputs())))
            controller.step(k * h, h)
            plant.step(k * h, h, u, tau_ext)
            controller.set_inputs([0, 1, 2, 3], list(plant.outputs()[:4]))
        loops.append(rows)
    assert loops[0] == loops[1]


@pytest.fixture(scope="module")
def pure_fmus(tmp_path_factory) -> Path:
    """The FMUs built with the accelerator off: the bundled sources only."""
    out = tmp_path_factory.mktemp("pure-fmus")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(ENVIRONMENT, "0")
        build_fmus(out, quiet=True)
    return out


#: Runs compared: the paper's loop, a variant, both baselines, and a fall (the interpolated crossing).
RUNS = (
    ("tsmc-ndo", 30.0, {}),
    ("tsmc-ndo", 5.0, {**VARIANT, "plant.mb": 400.0}),
    ("tsmc", 5.0, {}),
    ("lqr", 5.0, {}),
    ("lqr", 5.0, {"plant.theta_b0": 1.5}),
)


def _same_runs(a_fmus: Path, b_fmus: Path) -> list[str]:
    """The runs of :data:`RUNS` whose recordings differ in any bit."""
    differ = []
    for controller, stop, parameters in RUNS:
        a = simulate_closed_loop(a_fmus, controller, stop_time=stop, parameters=parameters)
        b = simulate_closed_loop(b_fmus, controller, stop_time=stop, parameters=parameters)
        assert a.completed and b.completed, (a.message, b.message)
        assert a.names == b.names
        if a.data.tobytes() != b.data.tobytes():
            differ.append(f"{controller} {parameters}")
    return differ


def test_compiled_and_pure_fmus_record_the_same_bits(fmus, pure_fmus):
    """Every run through the compiled FMUs equals the same run through the pure-Python ones, bit for bit."""
    assert accelerator_mode() not in fmu_tag(pure_fmus / "MwipPlant.fmu")  # two builds, two package names
    assert fmu_tag(pure_fmus / "MwipPlant.fmu") != fmu_tag(fmus / "MwipPlant.fmu")
    fell = simulate_closed_loop(pure_fmus, "lqr", stop_time=5.0, parameters={"plant.theta_b0": 1.5})
    assert fell["plant.fallen"][-1] == 1.0  # premise: the last run exercises the fall
    assert _same_runs(fmus, pure_fmus) == []


def _has_fma() -> bool:
    try:
        return " fma " in f" {Path('/proc/cpuinfo').read_text().replace(chr(10), ' ')} "
    except OSError:
        return False


@pytest.mark.skipif(not _has_fma(), reason="the planted defect needs a CPU with fused multiply-add (FMA3)")
def test_the_identity_check_sees_fused_arithmetic(fmus, pure_fmus, tmp_path, monkeypatch):
    """Planted defect: compiled with contraction into fused multiply-adds, the FMUs record other bits."""
    monkeypatch.setattr(accelerate, "CFLAGS", "-mfma -ffp-contract=fast")
    monkeypatch.setenv("MYPYC_OPT_LEVEL", "3")  # gcc contracts at -O2 and above
    fused = tmp_path / "fused"
    build_fmus(fused, quiet=True)
    assert _same_runs(fused, pure_fmus) != []
    assert np.isfinite(simulate_closed_loop(fused, "tsmc-ndo", stop_time=1.0).data).all()


def test_without_mypyc_the_fmus_bundle_the_sources_and_say_so(tmp_path):
    """No mypyc in the build's Python: the build says so and the FMU runs its sources, under another tag."""
    code = (
        "import sys; sys.modules['mypyc'] = None; from mwip_cosim.build import main; "
        f"sys.exit(main(['--out', {str(tmp_path)!r}, '--model', 'MwipPlant']))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "compiled core: off (mypyc is not installed)" in p.stdout
    with zipfile.ZipFile(tmp_path / "MwipPlant.fmu") as zf:
        names = zf.namelist()
        page = zf.read("documentation/index.html").decode()
    assert not [n for n in names if n.endswith(SUFFIX)]
    assert "pure Python: the bundled sources of mwip.core, for every Python" in page
