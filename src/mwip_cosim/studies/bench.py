"""``mwip-cosim bench``: what a communication step costs in each master, measured in one run.

Not a timed test: it measures and reports. On the same FMU files it times

1. our master on the paper's scenario (30 s at 1 ms, TSMC-NDO), as ``simulate_closed_loop``;
2. a raw-ctypes Gauss-Seidel loop on the same FMUs, with the calls our master makes per step
   (2 ``fmi2DoStep``, 2 ``fmi2SetReal``, 2 ``fmi2GetReal``: the fall flag is a Real) through
   preallocated arrays: the floor for any Python master on these FMUs;
3. the same raw loop on *trivial* FMUs (same interface, ``do_step`` does nothing): the FMI-call floor
   of the FMUs' runtime itself;
4. fmpy's ``simulate_ssp`` on the package of :func:`~.ssp.export_ssp`;
5. libcosim (:func:`~.libcosim.simulate_libcosim`), in the calling thread (how we run it) and with
   its default worker threads;
6. the in-process loop of the same math, without FMI (:func:`~.inprocess.simulate_inprocess`);
7. a plain C host (``c_host/fmi_host.c``, no Python in its process): the cost of single FMI calls on
   the trivial plant, and the scenario's loop, with our runtime and with pythonfmu 0.7's stock runtime
   (libpython preloaded, as that runtime needs); the stock FMUs are built from the same sources in a
   temporary folder for this comparison only;

then the scaling of our master against the horizon, the number of plant/controller pairs in one
master and the communication step, and optionally the verification suite per profile. Medians of
``repeats`` runs; ratios from the same run. Writes ``OUT/bench.json``, ``OUT/bench.md`` and
``OUT/bench.png``.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from mwip_cosim.extras import LIBCOSIM, require_extra
from mwip_cosim.master import Connection, Instance, simulate
from mwip_cosim.scenario import (
    CLOSED_LOOP,
    CONTROLLER_OUTPUTS,
    FALL_OUTPUT,
    PLANT_INPUTS,
    STATES,
    closed_loop_fmus,
)
from mwip_cosim.studies.integrator import integrator_study
from mwip_cosim.studies.step_cost import adapter_loop, core_loop, fmu_core, split

#: The goals of the performance issues: (what, against, at most). ``what`` and ``against`` name
#: measurements and the limit bounds the ratio of their medians; with ``against`` None, the limit is
#: absolute, in the unit of ``what`` (µs per call for the C host's single calls).
GOALS = (
    ("mwip-cosim", "raw ctypes loop, same FMUs", 1.25),
    ("mwip-cosim", "fmpy simulate_ssp", 1 / 3),
    ("mwip-cosim", "libcosim", 1 / 10),
    ("mwip-cosim", "libcosim, worker threads", 1 / 10),
    ("C host fmi2GetReal of 4, our runtime", None, 1.5),
    ("C host fmi2SetReal of 1, our runtime", None, 1.5),
    ("C host fmi2DoStep, our runtime", None, 1.5),
    ("C host loop, our runtime", "C host loop, stock runtime preloaded", 1 / 3),
)

#: The single calls of ``fmi_host calls``: its output key and the label in the report.
C_HOST_CALLS = (("getReal4_us", "fmi2GetReal of 4"), ("setReal1_us", "fmi2SetReal of 1"), ("doStep_us", "fmi2DoStep"))

#: FMI calls per step of the raw loop (:func:`raw_loop`): 2 fmi2DoStep, 2 fmi2SetReal, 2 fmi2GetReal.
CALLS_PER_STEP = 6

#: The two runtimes of the C host section: ours, and pythonfmu 0.7's stock one (for the comparison only).
RUNTIMES = (("ours", "our runtime"), ("stock", "stock runtime preloaded"))

#: The third, with ``bench --against``: the other build's runtime, on its own FMUs for the loop and on our
#: trivial plant for the single calls (its binary in place of ours: the runtime is all that differs).
OTHER_RUNTIME = ("other", "the other build's runtime")

#: Against another build (``bench --against``): each of our figures at most this times the other build's
#: (issue 24: the runtime's guarantees cost no more than 10 % against 4b854ef, per call and per step).
AGAINST_GOAL = 1.10

#: The trivial FMU's slave, a module of its package, with pythonfmu's names from the package's copy of
#: :mod:`mwip.fmi.pythonfmu_api` (which the build points at the FMU's own pythonfmu).
_TRIVIAL = '''"""A trivial FMU for mwip-cosim bench: the interface of {model}, no computation."""

from .pythonfmu_api import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class {name}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n in {inputs!r}:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        for n in {outputs!r}:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.exact))

    def do_step(self, current_time, step_size):
        return True
'''

#: Only in the stock-runtime FMUs of the comparison, never in ours: pythonfmu 0.7's binary releases the
#: entry module's namespace dict once too often per fmi2Instantiate (its findClass calls Py_DECREF on
#: the borrowed result of PyModule_GetDict). This line runs at the import and at each re-execution of
#: the script and keeps the count one above the truth, so that the namespace is never freed under it.
_STOCK_DEFECT_WORKAROUND = """
import ctypes

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))  # the stock runtime's defect, see mwip_cosim/studies/bench.py
"""

_TRIVIAL_SPECS = {
    "plant": ("MwipBenchTrivialPlant", PLANT_INPUTS, (*STATES, FALL_OUTPUT)),
    "controller": ("MwipBenchTrivialController", STATES, CONTROLLER_OUTPUTS),
}


def _build_fmu(
    package: Path, module: str, class_name: str, dest: Path, stock: bool, runtime: dict | None, pythonfmu_api: str
) -> Path:
    """Build the FMU ``dest`` of ``package``: with our runtime, or (``stock``) pythonfmu's binary kept.

    The stock FMU keeps pythonfmu's own runtime and its plain copy of pythonfmu too (that runtime puts
    ``resources/`` on ``sys.path``); its entry script carries :data:`_STOCK_DEFECT_WORKAROUND`.
    """
    from mwip_cosim.build import build_python_fmu, entry_script, pythonfmu_build

    entry = f"{package.name}_entry"
    if not stock:
        return build_python_fmu(
            package, module, class_name, dest, entry, runtime, pythonfmu_api, needsExecutionTool=False
        )
    script = package.parent / f"{entry}.py"
    script.write_text(entry_script(class_name, package.name, module, preamble=_STOCK_DEFECT_WORKAROUND))
    return pythonfmu_build(script, dest, (package,), needsExecutionTool=False)


def build_trivial_fmus(out: Path, stock: bool = False) -> dict[str, Path]:
    """Build the two trivial FMUs (plant and controller interfaces), with our runtime.

    Parameters
    ----------
    out : pathlib.Path
        Directory for the FMUs.
    stock : bool, optional
        Keep pythonfmu 0.7's stock binary instead (for the comparison only; the entry script then
        carries :data:`_STOCK_DEFECT_WORKAROUND`).

    Returns
    -------
    dict of str to pathlib.Path
        ``{"plant": ..., "controller": ...}``.
    """
    from mwip_cosim.build import PYTHONFMU_API, compile_runtime, source_dir

    api = source_dir() / f"{PYTHONFMU_API.replace('.', '/')}.py"
    fmus = {}
    with tempfile.TemporaryDirectory(prefix="mwip_trivial_") as tmp:
        tmp = Path(tmp)
        runtime = None if stock else {"linux64": compile_runtime(tmp)}
        for role, (name, inputs, outputs) in _TRIVIAL_SPECS.items():
            text = _TRIVIAL.format(model=role, name=name, inputs=inputs, outputs=outputs)
            # Named by its content, as ours are: FMUs built from other code never share a module name.
            digest = hashlib.sha256((text + api.read_text()).encode()).hexdigest()[:12]
            package = tmp / f"{name.lower()}{'_stock' if stock else ''}_{digest}"
            package.mkdir()
            (package / "__init__.py").write_text(f'"""The trivial {role} FMU of mwip-cosim bench."""\n')
            (package / "slave.py").write_text(text)
            shutil.copy(api, package / "pythonfmu_api.py")
            fmus[role] = _build_fmu(package, "slave", name, out / f"{name}.fmu", stock, runtime, "pythonfmu_api")
    return fmus


def build_stock_fmus(out: Path, models: tuple[str, ...] = ("MwipPlant", "TsmcNdoController")) -> dict[str, Path]:
    """The project's FMUs from the same sources as :func:`~.build.build_fmus`, with pythonfmu's stock binary.

    For the comparison of ``mwip-cosim bench`` only (built into a temporary folder, never shipped):
    the entry script carries :data:`_STOCK_DEFECT_WORKAROUND`, and the bundled package and the script
    get a ``_stock`` suffix, so that no module name is shared with our FMUs.

    Parameters
    ----------
    out : pathlib.Path
        Directory for the FMUs.
    models : tuple of str, optional
        Model identifiers of :data:`~.build.FMUS`.

    Returns
    -------
    dict of str to pathlib.Path
        Model identifier to FMU.
    """
    from mwip_cosim.build import FMUS, PYTHONFMU_API, bundled_package, source_dir, source_tag

    tag = source_tag()
    fmus = {}
    with tempfile.TemporaryDirectory(prefix="mwip_stock_") as staging:
        staging = Path(staging)
        for spec in (s for s in FMUS if s.model in models):
            package = staging / f"{bundled_package(spec.model, tag)}_stock"
            shutil.copytree(source_dir(), package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            dest = out / f"{spec.model}.fmu"
            fmus[spec.model] = _build_fmu(package, spec.module, spec.model, dest, True, None, PYTHONFMU_API)
    return fmus


def raw_loop(fmus: dict[str, Path], stop_time: float, step: float) -> float:
    """Wall time of a raw-ctypes Gauss-Seidel loop over a plant and a controller FMU.

    Per step, the calls our master makes: both ``fmi2DoStep``, the plant's outputs into the
    controller's inputs (with the fall flag, a Real, in the same call), the controller's outputs, ``u`` into
    the plant.

    Parameters
    ----------
    fmus : dict of str to pathlib.Path
        ``{"plant": ..., "controller": ...}``.
    stop_time : float
        End time [s].
    step : float
        Communication step [s].

    Returns
    -------
    float
        Seconds for the stepping loop.
    """
    log: list = []
    p = Instance("plant", fmus["plant"], log, False)
    c = Instance("controller", fmus["controller"], log, False)
    try:
        # The state and the fall flag (a Real) in one fmi2GetReal; the state, the first four, into the controller.
        x_vr = (ctypes.c_uint * 5)(*[p.variable(n).valueReference for n in (*STATES, FALL_OUTPUT)])
        xin_vr = (ctypes.c_uint * 4)(*[c.variable(n).valueReference for n in STATES])
        y_vr = (ctypes.c_uint * len(c.real_outputs))(*[v.valueReference for v in c.real_outputs])
        uin_vr = (ctypes.c_uint * 1)(p.variable("u").valueReference)
        x, y = (ctypes.c_double * 5)(), (ctypes.c_double * len(c.real_outputs))()
        for inst in (p, c):
            inst.fmu.setupExperiment(startTime=0.0)
            inst.fmu.enterInitializationMode()
        gp, sc, gc, sp = p.raw_get_real, c.raw_set_real, c.raw_get_real, p.raw_set_real
        pc, cc = p.component, c.component
        xa, ya = ctypes.addressof(x), ctypes.addressof(y)

        def exchange() -> None:
            gp(pc, x_vr, 5, xa)
            sc(cc, xin_vr, 4, xa)
            gc(cc, y_vr, len(y), ya)
            sp(pc, uin_vr, 1, ya)

        exchange()
        for inst in (p, c):
            inst.fmu.exitInitializationMode()
        dp, dc = p.raw_do_step, c.raw_do_step
        n = round(stop_time / step)
        wall = time.perf_counter()
        exchange()
        for k in range(n):
            t = k * step
            dp(pc, t, step, 1)
            dc(cc, t, step, 1)
            exchange()
        return time.perf_counter() - wall
    finally:
        p.free()
        c.free()


def _median(run: Callable[[], float], repeats: int) -> tuple[float, list[float]]:
    times = [run() for _ in range(repeats)]
    return statistics.median(times), times


#: Exit statuses of a stock-runtime run that are recorded, not fatal, when its output is complete: the
#: stock runtime may abort at process exit (heap corruption in its library destructor), after the work.
STOCK_EXIT_ABORTS = (-6, 134)


def run_c_host(exe: Path, args: list[str], stock: bool, keys: tuple[str, ...]) -> tuple[dict[str, float], int]:
    """Run ``fmi_host`` once and read its ``key=value`` results.

    Parameters
    ----------
    exe : pathlib.Path
        The compiled host (:func:`~.build.compile_c_host`).
    args : list of str
        Its command and arguments (``calls PLANT N``, ``loop PLANT CONTROLLER STOP STEP``).
    stock : bool
        The FMUs carry the stock runtime, which needs libpython preloaded (:func:`~.build.c_host_env`).
    keys : tuple of str
        The results the output must hold.

    Returns
    -------
    tuple of (dict of str to float, int)
        The results and the exit status (0, or for the stock runtime one of :data:`STOCK_EXIT_ABORTS`).

    Raises
    ------
    RuntimeError
        If the output lacks a key, a loop failed, or the exit status is another one.
    """
    from mwip_cosim.build import c_host_env

    p = subprocess.run(
        [str(exe), *args], capture_output=True, text=True, env=c_host_env(preload_libpython=stock), check=False
    )
    values = {k: float(v) for k, v in re.findall(r"\b(\w+)=(\S+)", p.stdout) if k in keys}
    ok = p.returncode == 0 or (stock and p.returncode in STOCK_EXIT_ABORTS)
    if not ok or set(values) != set(keys) or values.get("failed", 0.0) != 0.0:
        tail = "\n".join((p.stdout + p.stderr).strip().splitlines()[-5:])
        runtime = "stock runtime" if stock else "our runtime"
        raise RuntimeError(f"fmi_host {args[0]} ({runtime}) exited with {p.returncode}: {tail}")
    return values, p.returncode


def with_binary_of(fmu: Path, donor: Path, out: Path) -> Path:
    """A copy of ``fmu`` at ``out`` whose linux64 binary is that of the FMU ``donor`` (another build's runtime).

    Parameters
    ----------
    fmu : pathlib.Path
        The FMU to copy (ours).
    donor : pathlib.Path
        An FMU whose ``binaries/linux64/*.so`` is the runtime to run ``fmu``'s slave with.
    out : pathlib.Path
        The FMU to write.

    Returns
    -------
    pathlib.Path
        ``out``.
    """
    with zipfile.ZipFile(donor) as zd:
        (binary,) = [n for n in zd.namelist() if n.startswith("binaries/linux64/") and n.endswith(".so")]
        runtime = zd.read(binary)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            ours = info.filename.startswith("binaries/linux64/") and info.filename.endswith(".so")
            zout.writestr(info, runtime if ours else zin.read(info))
    return out


def c_host_fmus(
    fmus_dir: Path, work: Path, trivial_plant: Path | None = None, other_fmus: Path | None = None
) -> dict[str, dict[str, Path]]:
    """The FMUs of :func:`c_host_bench`: ours from ``fmus_dir``, and the stock-runtime ones built into ``work``.

    Parameters
    ----------
    fmus_dir : pathlib.Path
        Directory of our built FMUs.
    work : pathlib.Path
        Directory for the FMUs built here (the stock ones, and our trivial plant if not given).
    trivial_plant : pathlib.Path, optional
        Our trivial plant, if already built (:func:`build_trivial_fmus`).
    other_fmus : pathlib.Path, optional
        Another build's FMU directory: adds :data:`OTHER_RUNTIME`, its plant and controller, and our
        trivial plant with its runtime (:func:`with_binary_of`).

    Returns
    -------
    dict
        Per runtime (``"ours"``, ``"stock"``, with ``other_fmus`` ``"other"``): the FMUs ``trivial``,
        ``plant`` and ``controller``.
    """
    project = closed_loop_fmus(fmus_dir)
    stock = build_stock_fmus(work)
    trivial = trivial_plant or build_trivial_fmus(work / "trivial")["plant"]
    fmus = {
        "ours": {"trivial": trivial, "plant": project["plant"], "controller": project["controller"]},
        "stock": {
            "trivial": build_trivial_fmus(work / "trivial_stock", stock=True)["plant"],
            "plant": stock["MwipPlant"],
            "controller": stock["TsmcNdoController"],
        },
    }
    if other_fmus is not None:
        other = closed_loop_fmus(other_fmus)
        fmus["other"] = {
            "trivial": with_binary_of(trivial, other["plant"], work / "trivial_other" / trivial.name),
            "plant": other["plant"],
            "controller": other["controller"],
        }
    return fmus


def _relative_difference(a: float, b: float) -> float:
    scale = max(abs(a), abs(b))
    return abs(a - b) / scale if scale else 0.0


def c_host_bench(
    fmus: dict[str, dict[str, Path]],
    work: Path,
    repeats: int,
    stop_time: float,
    step: float,
    calls: int = 100_000,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Single-call costs and the closed loop in a plain C host, with our runtime and with the stock one.

    The host is compiled once into ``work``. Per runtime: ``fmi_host calls`` on the trivial plant
    (µs per call of getReal of the 4 outputs, setReal of ``u``, doStep) and ``fmi_host loop`` of the
    plant and the TSMC-NDO controller (the host's own wall time; its late error and final angle).
    Our runtime runs with PATH only; the stock runtime with libpython preloaded. The runs of the two
    alternate; medians over ``repeats``.

    Parameters
    ----------
    fmus : dict
        Per runtime (``"ours"``, ``"stock"``, optionally ``"other"``: :func:`c_host_fmus`), the FMUs
        ``trivial`` (the trivial plant), ``plant`` and ``controller``.
    work : pathlib.Path
        A scratch directory (the host and the unpacked FMUs).
    repeats : int
        Runs per measurement.
    stop_time : float
        Horizon of the loop [s].
    step : float
        Communication step [s].
    calls : int, optional
        Calls per single-call measurement.
    progress : callable, optional
        Receives one line per measurement.

    Returns
    -------
    dict
        ``calls`` and ``loop`` per runtime, with the runs and their exit statuses; the relative
        differences of the two runtimes' late errors and final angles.
    """
    from mwip_cosim.build import compile_c_host, unpack_fmu

    say = progress or (lambda line: None)
    work.mkdir(parents=True, exist_ok=True)
    exe = compile_c_host(work / "fmi_host")
    runtimes = [(k, label) for k, label in (*RUNTIMES, OTHER_RUNTIME) if k in fmus]
    dirs = {k: {role: unpack_fmu(f, work / k / role) for role, f in fmus[k].items()} for k, _ in runtimes}
    call_keys = tuple(k for k, _ in C_HOST_CALLS)
    loop_keys = ("late_max_abs_theta_b", "theta_b_end", "failed", "wall_s")
    runs: dict[tuple[str, str], list] = {(k, what): [] for k, _ in runtimes for what in ("calls", "loop")}
    for _ in range(repeats):
        for key, label in runtimes:
            d, stock = dirs[key], key == "stock"
            say(f"bench: C host, single calls, {label}")
            runs[key, "calls"].append(run_c_host(exe, ["calls", str(d["trivial"]), str(calls)], stock, call_keys))
            say(f"bench: C host, {stop_time:g} s loop, {label}")
            loop = ["loop", str(d["plant"]), str(d["controller"]), repr(stop_time), repr(step)]
            runs[key, "loop"].append(run_c_host(exe, loop, stock, loop_keys))
    section: dict = {"calls_per_measurement": calls, "calls": {}, "loop": {}}
    for key, label in runtimes:
        values, statuses = zip(*runs[key, "calls"], strict=True)
        medians = {k: statistics.median(v[k] for v in values) for k in call_keys}
        section["calls"][key] = {"label": label, **medians, "runs": list(values), "exit_statuses": list(statuses)}
        values, statuses = zip(*runs[key, "loop"], strict=True)
        walls = [v["wall_s"] for v in values]
        section["loop"][key] = {
            "label": label,
            "wall_s": statistics.median(walls),
            "runs_s": walls,
            "late_max_abs_theta_b": values[0]["late_max_abs_theta_b"],
            "theta_b_end": values[0]["theta_b_end"],
            "runs": list(values),
            "exit_statuses": list(statuses),
        }
        say(f"bench: C host, {label}: loop {section['loop'][key]['wall_s']:.3f} s")
    ours, stock = section["loop"]["ours"], section["loop"]["stock"]
    for name in ("late_max_abs_theta_b", "theta_b_end"):
        section[f"{name}_relative_difference"] = _relative_difference(ours[name], stock[name])
    return section


def pairs_loop(fmus_dir: Path, pairs: int, stop_time: float, step: float) -> float:
    """Wall time of our master stepping ``pairs`` independent closed loops.

    Parameters
    ----------
    fmus_dir : pathlib.Path
        Directory of the built FMUs.
    pairs : int
        Number of plant/controller pairs.
    stop_time : float
        End time [s].
    step : float
        Communication step [s].

    Returns
    -------
    float
        Seconds for the stepping loop.
    """
    base = closed_loop_fmus(fmus_dir)
    fmus, connections = {}, []
    for i in range(pairs):
        fmus[f"plant{i}"], fmus[f"controller{i}"] = base["plant"], base["controller"]
        for c in CLOSED_LOOP:
            rename = {"plant": f"plant{i}", "controller": f"controller{i}"}
            src, sv = Connection.split(c.source)
            dst, dv = Connection.split(c.target)
            connections.append(Connection(f"{rename[src]}.{sv}", f"{rename[dst]}.{dv}"))
    return simulate(fmus, connections, stop_time=stop_time, step_size=step).wall_time


@dataclass
class BenchReport:
    """What ``mwip-cosim bench`` measured; :meth:`to_json` is ``bench.json``.

    Attributes
    ----------
    stop_time_s : float
        Horizon of the main comparison [s].
    step_s : float
        Communication step [s].
    steps : int
        Steps of the main comparison.
    repeats : int
        Runs per measurement.
    results : dict
        Per master: ``median_s``, ``runs_s``, ``us_per_step``.
    goals : list of dict
        One per :data:`GOALS`: ``what``, ``against``, ``ratio`` or ``value``, ``goal``, ``met``.
    wall_goal : dict
        The scenario in about a second: ``goal_s``, ``measured_s``, ``met``.
    c_host : dict
        :func:`c_host_bench`.
    scaling : dict
        ``horizon``, ``pairs`` and ``step``: rows of ``wall_s`` and ``us_per_step``.
    verification_wall_s : dict
        Wall time of ``mwip-cosim verify`` per profile [s].
    sweep_efficiency : dict
        :func:`mwip_cosim.studies.sweep.sweep_efficiency` (empty when not measured).
    stepping : dict
        :func:`stepping_against` another build (empty when not measured).
    integrator : dict
        :func:`mwip_cosim.studies.integrator.integrator_study`, with the plant FMU's own RK4 step timed.
    """

    stop_time_s: float
    step_s: float
    steps: int
    repeats: int
    results: dict
    goals: list
    wall_goal: dict
    c_host: dict
    scaling: dict
    verification_wall_s: dict
    sweep_efficiency: dict
    stepping: dict
    integrator: dict

    def analysis(self) -> dict:
        """The derived figures the report explains the goals with.

        Returns
        -------
        dict
            ``against_raw_loop`` (each master's median over the raw loop's on the same FMUs),
            ``master_overhead_us_per_step`` (ours over that raw loop), ``fmi_call_us`` (a call on trivial
            FMUs, 6 per step), ``python_floor_s`` (the raw loop on the same FMUs over the scenario: the
            math, the adapters and the bridge, below which no Python master goes), ``split_us_per_step``
            (:func:`~mwip_cosim.studies.step_cost.split`), and for the C host ``c_host_loop_us_per_step`` per runtime,
            ``c_host_loop_gap_us``, ``c_host_calls_gap_us``, ``c_host_stock_over_ours`` per single call,
            ``c_host_ours_over_other`` (with ``bench --against``: per single call and ``loop`` per step; else
            empty) and ``c_host_stock_exit_statuses`` (the non-zero ones).
        """
        res, n, c = self.results, self.steps, self.c_host
        floor = res["raw ctypes loop, same FMUs"]["median_s"]
        fmus_cost = res["raw ctypes loop, same FMUs"]["us_per_step"]
        trivial = res["raw ctypes loop, trivial FMUs"]["us_per_step"]
        ours, stock = c["calls"]["ours"], c["calls"]["stock"]
        loop = {k: c["loop"][k]["wall_s"] / n * 1e6 for k in c["loop"]}
        against = {}
        if "other" in c["calls"]:  # bench --against: ours over the other build's, per call and per step
            other = c["calls"]["other"]
            against = {k: ours[k] / other[k] for k, _ in C_HOST_CALLS} | {"loop": loop["ours"] / loop["other"]}
        return {
            "against_raw_loop": {name: r["median_s"] / floor for name, r in res.items()},
            "master_overhead_us_per_step": res["mwip-cosim"]["us_per_step"] - fmus_cost,
            "fmi_call_us": trivial / CALLS_PER_STEP,
            "python_floor_s": floor,
            "c_host_loop_us_per_step": loop,
            "c_host_loop_gap_us": loop["stock"] - loop["ours"],
            # Per step the loop makes 2 doStep, 2 getReal (4 values, 1 value) and 2 setReal (4 values,
            # 1 value): twice each single call, roughly.
            "c_host_calls_gap_us": 2 * sum(stock[k] - ours[k] for k, _ in C_HOST_CALLS),
            "c_host_stock_over_ours": {k: stock[k] / ours[k] for k, _ in C_HOST_CALLS},
            "c_host_ours_over_other": against,
            "c_host_stock_exit_statuses": sorted(
                {s for k in ("calls", "loop") for s in c[k]["stock"]["exit_statuses"] if s}
            ),
            "split_us_per_step": split({name: r["us_per_step"] for name, r in res.items()}),
        }

    def to_json(self) -> dict:
        """The report as plain data (``bench.json``): the measurements, then their :meth:`analysis`.

        Returns
        -------
        dict
            The fields, and ``analysis``.
        """
        return asdict(self) | {"analysis": self.analysis()}


def measure_bench(
    fmus_dir: str | Path,
    repeats: int,
    stop_time: float,
    step: float,
    verify_profiles: tuple[str, ...] = (),
    progress: Callable[[str], None] | None = None,
    sweep_samples: int = 64,
    sweep_stop_time: float = 10.0,
    against: tuple[str, str] | None = None,
) -> BenchReport:
    """Measure every master on the same FMUs, then the scaling and (optionally) the verification profiles.

    The defaults (3 repeats, the paper's 30 s at 1 ms) are :func:`mwip_cosim.reporting.bench.run_bench`'s.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    repeats : int
        Runs per measurement; medians are reported.
    stop_time : float
        Horizon of the main comparison [s].
    step : float
        Communication step [s].
    verify_profiles : tuple of str, optional
        Also time ``mwip-cosim verify --profile P`` for each (minutes).
    progress : callable, optional
        Receives one line per measurement.
    sweep_samples : int, optional
        Samples of the sweep's efficiency measurement (2 workers against 1; 0: not measured).
    sweep_stop_time : float, optional
        End time of each of those co-simulations [s].
    against : tuple of str, optional
        ``(cli, fmus)``: another build's ``mwip-cosim`` and FMUs, whose ``simulate`` process is timed
        beside ours (:func:`stepping_against`), and whose runtime runs in the C host beside ours
        (:func:`c_host_fmus`); each of our figures is judged against it (:data:`AGAINST_GOAL`).

    Returns
    -------
    BenchReport
        The measurements.
    """
    require_extra(LIBCOSIM, "interop", "mwip-cosim bench (it measures libcosim)")  # before any measurement
    from mwip_cosim.interop.libcosim import simulate_libcosim
    from mwip_cosim.interop.ssp import export_ssp, simulate_ssp_fmpy
    from mwip_cosim.reference.inprocess import simulate_inprocess
    from mwip_cosim.scenario import simulate_closed_loop

    say = progress or (lambda line: None)
    fmus_dir = Path(fmus_dir)
    n = round(stop_time / step)
    results: dict[str, dict] = {}

    def record(name: str, run: Callable[[], float]) -> None:
        say(f"bench: {name}")
        median, times = _median(run, repeats)
        results[name] = {"median_s": median, "runs_s": times, "us_per_step": median / n * 1e6}
        say(f"bench: {name}: {median:.3f} s ({median / n * 1e6:.1f} us/step)")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        trivial = build_trivial_fmus(tmp / "trivial")
        ssp = export_ssp(fmus_dir, tmp / "loop.ssp", stop_time=stop_time, step=step)
        record("mwip-cosim", lambda: simulate_closed_loop(fmus_dir, stop_time=stop_time, step=step).wall_time)
        record("raw ctypes loop, same FMUs", lambda: raw_loop(closed_loop_fmus(fmus_dir), stop_time, step))
        record("raw ctypes loop, trivial FMUs", lambda: raw_loop(trivial, stop_time, step))
        record("fmpy simulate_ssp", lambda: _timed(lambda: simulate_ssp_fmpy(ssp)))
        record(
            "libcosim",
            lambda: simulate_libcosim(closed_loop_fmus(fmus_dir), CLOSED_LOOP, stop_time, step)["wall_time"],
        )
        record(
            "libcosim, worker threads",
            lambda: simulate_libcosim(closed_loop_fmus(fmus_dir), CLOSED_LOOP, stop_time, step, worker_threads=True)[
                "wall_time"
            ],
        )
        record("in-process loop, no FMI", lambda: _timed(lambda: simulate_inprocess(step, stop_time)))
        # The layers of a step (mwip_cosim.studies.step_cost): the same loop with fewer layers.
        record(
            "Python slaves called directly, same FMUs",
            lambda: adapter_loop(closed_loop_fmus(fmus_dir), tmp / "split", stop_time, step, CONTROLLER_OUTPUTS),
        )
        record(
            "core objects, same FMUs",
            lambda: core_loop(closed_loop_fmus(fmus_dir), tmp / "split", stop_time, step, CONTROLLER_OUTPUTS),
        )
        record(
            "Python slaves called directly, trivial FMUs",
            lambda: adapter_loop(trivial, tmp / "split-trivial", stop_time, step, CONTROLLER_OUTPUTS),
        )
        say("bench: the plant's integrator, RK4 and RK3 against a fine reference")
        plant_core = fmu_core(closed_loop_fmus(fmus_dir)["plant"], tmp / "integrator")
        integrator = integrator_study(stop_time, step, fmu_plant=plant_core)
        stepping = {}
        if against is not None:
            say(f"bench: mwip-cosim simulate of this build and of {against[0]}, side by side")
            stepping = stepping_against(*against, fmus_dir, repeats, stop_time, step, tmp)
        c_host = c_host_bench(
            # The stock runtime's FMUs, for the C host's comparison only (this folder, never shipped).
            c_host_fmus(fmus_dir, tmp / "stock", trivial["plant"], Path(against[1]) if against else None),
            tmp / "c_host",
            repeats,
            stop_time,
            step,
            progress=say,
        )
    for key, label in (*RUNTIMES, OTHER_RUNTIME):
        if key not in c_host["loop"]:
            continue
        loop = c_host["loop"][key]
        results[f"C host loop, {label}"] = {
            "median_s": loop["wall_s"],
            "runs_s": loop["runs_s"],
            "us_per_step": loop["wall_s"] / n * 1e6,
        }

    scaling: dict[str, list] = {"horizon": [], "pairs": [], "step": []}

    # Horizons as fractions of stop_time (2, 5, 10, 20 s for the paper's 30 s), whole numbers of steps.
    def steps_of(fraction: float, h: float = step) -> float:
        return max(1, round(stop_time * fraction / h)) * h

    def per_step(wall: float, horizon: float, h: float) -> float:
        return wall / round(horizon / h) * 1e6

    for horizon in (steps_of(1 / 15), steps_of(1 / 6), steps_of(1 / 3), steps_of(2 / 3)):
        say(f"bench: scaling, horizon {horizon:g} s")
        wall = simulate_closed_loop(fmus_dir, stop_time=horizon, step=step).wall_time
        scaling["horizon"].append(
            {"stop_time_s": horizon, "wall_s": wall, "us_per_step": per_step(wall, horizon, step)}
        )
    short = steps_of(1 / 15)
    for pairs in (1, 2, 4, 8):
        say(f"bench: scaling, {pairs} pair(s)")
        wall = pairs_loop(fmus_dir, pairs, short, step)
        scaling["pairs"].append({"pairs": pairs, "wall_s": wall, "us_per_step": per_step(wall, short, step)})
    horizon = steps_of(1 / 6, 10 * step)
    for h in (0.5 * step, step, 2 * step, 5 * step, 10 * step):
        say(f"bench: scaling, h = {h * 1e3:g} ms")
        wall = simulate_closed_loop(fmus_dir, stop_time=horizon, step=h).wall_time
        scaling["step"].append({"step_s": h, "wall_s": wall, "us_per_step": per_step(wall, horizon, h)})

    verification = {}
    for profile in verify_profiles:
        say(f"bench: mwip-cosim verify --profile {profile}")
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            cmd = [sys.executable, "-m", "mwip_cosim.cli", "verify", "--profile", profile, "--quiet"]
            subprocess.run([*cmd, "--out", tmp, "--fmus", str(fmus_dir)], check=False, capture_output=True)
            verification[profile] = time.perf_counter() - t0

    efficiency = {}
    if sweep_samples:
        from mwip_cosim.studies.sweep import sweep_efficiency

        say(f"bench: the sweep's efficiency, {sweep_samples} samples of {sweep_stop_time:g} s, 2 workers against 1")
        efficiency = sweep_efficiency(fmus_dir, sweep_samples, sweep_stop_time, workers=2, step=step)

    ours = results["mwip-cosim"]["median_s"]
    measured = {name: r["median_s"] for name, r in results.items()}
    measured |= {f"C host {label}, our runtime": c_host["calls"]["ours"][k] for k, label in C_HOST_CALLS}
    goals = []
    for what, against, limit in GOALS:  # against None: an absolute limit, in the unit of `what`
        value = measured[what] if against is None else measured[what] / measured[against]
        key = "value" if against is None else "ratio"
        goals.append({"what": what, "against": against, key: value, "goal": limit, "met": value <= limit})
    if "other" in c_host["calls"]:  # bench --against: no figure more than AGAINST_GOAL times the other build's
        other_label = OTHER_RUNTIME[1]
        pairs = [
            (f"C host {label}, our runtime", c_host["calls"]["ours"][k], c_host["calls"]["other"][k], label)
            for k, label in C_HOST_CALLS
        ]
        pairs.append(
            (
                "C host loop, our runtime",
                measured["C host loop, our runtime"],
                measured[f"C host loop, {other_label}"],
                "loop",
            )
        )
        for what, mine, theirs, label in pairs:
            ratio = mine / theirs
            against_name = f"C host {label}, {other_label}"
            goals.append(
                {
                    "what": what,
                    "against": against_name,
                    "ratio": ratio,
                    "goal": AGAINST_GOAL,
                    "met": ratio <= AGAINST_GOAL,
                }
            )
    wall_goal = {"goal_s": 1.0, "measured_s": ours, "met": ours <= 1.0}
    return BenchReport(
        stop_time,
        step,
        n,
        repeats,
        results,
        goals,
        wall_goal,
        c_host,
        scaling,
        verification,
        efficiency,
        stepping,
        integrator,
    )


#: Steps of the short run whose time is subtracted: the process's start, imports, setup and exit.
SHORT_RUN_STEPS = 10


def written_after(command: list[str], output: Path, env: dict[str, str] | None = None) -> tuple[float, int]:
    """Seconds from starting ``command`` to the last write of its result file, and its exit status.

    The last modification time of ``output``, not the exit: another build's process may abort at
    exit (pythonfmu 0.7's runtime corrupts the heap in its library destructor) after its result is
    written.

    Parameters
    ----------
    command : list of str
        The process, which writes ``output``.
    output : pathlib.Path
        Its result file (removed first).
    env : dict, optional
        Variables added to this process's environment.

    Returns
    -------
    tuple of (float, int)
        The seconds, and the exit status.

    Raises
    ------
    RuntimeError
        If the process wrote no result file.
    """
    output.unlink(missing_ok=True)
    start = time.time_ns()
    done = subprocess.run(
        command,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        check=False,
        env={**os.environ, **(env or {})},
    )
    if not output.is_file():
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        raise RuntimeError(f"{' '.join(command)} wrote no {output} (exit status {done.returncode}): {last}")
    return (output.stat().st_mtime_ns - start) * 1e-9, done.returncode


def stepping_against(
    other_cli: str | Path,
    other_fmus: str | Path,
    fmus_dir: str | Path,
    repeats: int,
    stop_time: float,
    step: float,
    work: Path,
) -> dict:
    """``mwip-cosim simulate`` of this build and of another, side by side: the stepping of each process.

    A process's stepping is its time to the result file for ``stop_time`` minus that for
    :data:`SHORT_RUN_STEPS` steps (the start, imports, loading the FMUs, initialization and exit
    cancel). The runs alternate between the two builds, ``repeats`` times; medians.

    Parameters
    ----------
    other_cli : str or pathlib.Path
        The other build's ``mwip-cosim`` executable (its own venv).
    other_fmus : str or pathlib.Path
        The FMUs built by the other build's own ``build_fmus.py``.
    fmus_dir : str or pathlib.Path
        This build's FMUs.
    repeats : int
        Runs per measurement.
    stop_time, step : float
        The scenario [s].
    work : pathlib.Path
        Directory for the result files.

    Returns
    -------
    dict
        ``ours``, ``ours, CSV in-process`` (``MWIP_COSIM_CSV_HELPER=0``: the CSV written at the end in
        this process, as the other build writes it) and ``other``, each with ``stepping_s`` (median),
        ``long_s``, ``short_s`` (runs), ``exit_statuses`` and ``command``; ``speedup`` (other over ours),
        ``speedup_csv_in_process``, ``ratio`` (ours over other), ``goal`` (:data:`AGAINST_GOAL`, the most
        ratio) and ``met``.
    """
    from mwip_cosim.master.simulation import CSV_HELPER

    ours = [sys.executable, "-m", "mwip_cosim.cli", "simulate"]
    builds = {  # command, FMUs, environment
        "ours": (ours, Path(fmus_dir), {}),
        # Ours with the CSV written in-process at the end, as the other build writes it: what the helper adds.
        "ours, CSV in-process": (ours, Path(fmus_dir), {CSV_HELPER: "0"}),
        "other": ([str(other_cli), "simulate"], Path(other_fmus), {}),
    }
    runs: dict[str, dict[str, list]] = {k: {"long_s": [], "short_s": [], "exit_statuses": []} for k in builds}
    for _ in range(repeats):
        for key, (cli, fmus, env) in builds.items():
            for label, horizon in (("long_s", stop_time), ("short_s", SHORT_RUN_STEPS * step)):
                out = work / "stepping.csv"
                args = ["--fmus", str(fmus), "--stop-time", repr(horizon), "--step", repr(step), "--output", str(out)]
                seconds, status = written_after([*cli, *args], out, env)
                runs[key][label].append(seconds)
                runs[key]["exit_statuses"].append(status)
    result: dict = {}
    for key, r in runs.items():
        stepping = statistics.median(r["long_s"]) - statistics.median(r["short_s"])
        command = " ".join([*(f"{k}={v}" for k, v in builds[key][2].items()), *builds[key][0]])
        result[key] = {**r, "stepping_s": stepping, "command": command}

    def speedup(key: str) -> float:
        # A run too short for its stepping to stand out of the processes' noise has no ratio.
        mine = result[key]["stepping_s"]
        return result["other"]["stepping_s"] / mine if mine > 0 else math.nan

    mine, theirs = result["ours"]["stepping_s"], result["other"]["stepping_s"]
    ratio = mine / theirs if mine > 0 and theirs > 0 else math.nan
    return result | {
        "speedup": speedup("ours"),
        "speedup_csv_in_process": speedup("ours, CSV in-process"),
        "ratio": ratio,
        "goal": AGAINST_GOAL,
        "met": ratio <= AGAINST_GOAL,
    }


def _timed(run: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    run()
    return time.perf_counter() - t0
