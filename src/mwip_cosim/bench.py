"""``mwip-cosim bench``: what a communication step costs in each master, measured in one run.

Not a timed test: it measures and reports. On the same FMU files it times

1. our master on the paper's scenario (30 s at 1 ms, TSMC-NDO), as ``simulate_closed_loop``;
2. a raw-ctypes Gauss-Seidel loop on the same FMUs, with the calls our master makes per step
   (2 ``fmi2DoStep``, 2 ``fmi2SetReal``, 2 ``fmi2GetReal``, 1 ``fmi2GetBoolean``) through
   preallocated arrays: the floor for any Python master on these FMUs;
3. the same raw loop on *trivial* FMUs (same interface, ``do_step`` does nothing): the FMI-call floor
   of pythonfmu's runtime itself;
4. fmpy's ``simulate_ssp`` on the package of :func:`~.ssp.export_ssp`;
5. libcosim (:func:`~.libcosim.simulate_libcosim`), in the calling thread (how we run it) and with
   its default worker threads;
6. the in-process loop of the same math, without FMI (:func:`~.inprocess.simulate_inprocess`);

then the scaling of our master against the horizon, the number of plant/controller pairs in one
master and the communication step, and optionally the verification suite per profile. Medians of
``repeats`` runs; ratios from the same run. Writes ``OUT/bench.json``, ``OUT/bench.md`` and
``OUT/bench.png``.
"""

from __future__ import annotations

import ctypes
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

# The installed pythonfmu, imported before any FMU runs here: a pythonfmu FMU puts its bundled copy
# (without the builder's binaries) on sys.path, and the first import wins (build_trivial_fmus needs it).
import pythonfmu  # noqa: F401, E402

from .master import Connection, _Instance, simulate
from .scenario import CLOSED_LOOP, closed_loop_fmus

#: The goals of the performance issue, as ratios: (what, against, at most).
GOALS = (
    ("mwip-cosim", "raw ctypes loop, same FMUs", 1.25),
    ("mwip-cosim", "fmpy simulate_ssp", 1 / 3),
    ("mwip-cosim", "libcosim", 1 / 10),
    ("mwip-cosim", "libcosim, worker threads", 1 / 10),
)

_TRIVIAL = '''"""A trivial FMU for mwip-cosim bench: the interface of {model}, no computation."""

import ctypes

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))  # see ENTRY_SCRIPT in mwip_cosim/build.py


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
        for n in {flags!r}:
            setattr(self, n, False)
            self.register_variable(Boolean(n, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                           initial=Fmi2Initial.exact))

    def do_step(self, current_time, step_size):
        return True
'''


def build_trivial_fmus(out: Path) -> dict[str, Path]:
    """Build the two trivial FMUs (plant and controller interfaces) with pythonfmu.

    Parameters
    ----------
    out : pathlib.Path
        Directory for the FMUs.

    Returns
    -------
    dict of str to pathlib.Path
        ``{"plant": ..., "controller": ...}``.
    """
    from .build import installed_fmu_builder

    FmuBuilder = installed_fmu_builder()
    specs = {
        "plant": ("MwipBenchTrivialPlant", ("u", "tau_ext"), ("theta_w", "omega_w", "theta_b", "omega_b"), ("fallen",)),
        "controller": (
            "MwipBenchTrivialController",
            ("theta_w", "omega_w", "theta_b", "omega_b"),
            ("u", "S", "tau_d1_hat", "tau_d2_hat", "v"),
            (),
        ),
    }
    fmus = {}
    with tempfile.TemporaryDirectory() as tmp:
        for role, (name, inputs, outputs, flags) in specs.items():
            script = Path(tmp) / f"{name.lower()}.py"
            script.write_text(_TRIVIAL.format(model=role, name=name, inputs=inputs, outputs=outputs, flags=flags))
            fmus[role] = Path(FmuBuilder.build_FMU(script, dest=out, needsExecutionTool=False))
    return fmus


def raw_loop(fmus: dict[str, Path], stop_time: float, step: float) -> float:
    """Wall time of a raw-ctypes Gauss-Seidel loop over a plant and a controller FMU.

    Per step, the calls our master makes: both ``fmi2DoStep``, the plant's outputs into the
    controller's inputs, the controller's outputs, ``u`` into the plant, the plant's Boolean.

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
    p = _Instance("plant", fmus["plant"], log, False)
    c = _Instance("controller", fmus["controller"], log, False)
    try:
        state = ("theta_w", "omega_w", "theta_b", "omega_b")
        x_vr = (ctypes.c_uint * 4)(*[p.variable(n).valueReference for n in state])
        xin_vr = (ctypes.c_uint * 4)(*[c.variable(n).valueReference for n in state])
        y_vr = (ctypes.c_uint * len(c.real_outputs))(*[v.valueReference for v in c.real_outputs])
        uin_vr = (ctypes.c_uint * 1)(p.variable("u").valueReference)
        f_vr = (ctypes.c_uint * 1)(p.variable("fallen").valueReference)
        x, y, flag = (ctypes.c_double * 4)(), (ctypes.c_double * len(c.real_outputs))(), (ctypes.c_int * 1)()
        for inst in (p, c):
            inst.fmu.setupExperiment(startTime=0.0)
            inst.fmu.enterInitializationMode()
        gp, sc, gc, sp, gb = p.raw_get_real, c.raw_set_real, c.raw_get_real, p.raw_set_real, p.raw_get_boolean
        pc, cc = p.component, c.component
        xa, ya, fa = ctypes.addressof(x), ctypes.addressof(y), ctypes.addressof(flag)

        def exchange() -> None:
            gp(pc, x_vr, 4, xa)
            gb(pc, f_vr, 1, fa)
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


def run_bench(
    fmus_dir: str | Path,
    out: str | Path = "reports/perf",
    repeats: int = 3,
    stop_time: float = 30.0,
    step: float = 1e-3,
    verify_profiles: tuple[str, ...] = (),
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Measure every master on the same FMUs and write ``bench.json``, ``bench.md``, ``bench.png``.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    out : str or pathlib.Path, optional
        Output directory.
    repeats : int, optional
        Runs per measurement; medians are reported.
    stop_time : float, optional
        Horizon of the main comparison [s].
    step : float, optional
        Communication step [s].
    verify_profiles : tuple of str, optional
        Also time ``mwip-cosim verify --profile P`` for each (minutes).
    progress : callable, optional
        Receives one line per measurement.

    Returns
    -------
    dict
        The measurements (as written to ``bench.json``).
    """
    from .inprocess import simulate_inprocess
    from .libcosim import simulate_libcosim
    from .scenario import simulate_closed_loop
    from .ssp import export_ssp, simulate_ssp_fmpy

    say = progress or (lambda line: None)
    fmus_dir, out = Path(fmus_dir), Path(out)
    out.mkdir(parents=True, exist_ok=True)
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
        record("raw ctypes loop, trivial FMUs", lambda: _in_subprocess(trivial, stop_time, step))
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

    ours = results["mwip-cosim"]["median_s"]
    goals = []
    for what, against, limit in GOALS:
        ratio = results[what]["median_s"] / results[against]["median_s"]
        goals.append({"what": what, "against": against, "ratio": ratio, "goal": limit, "met": ratio <= limit})
    report = {
        "stop_time_s": stop_time,
        "step_s": step,
        "steps": n,
        "repeats": repeats,
        "results": results,
        "goals": goals,
        "wall_goal": {"goal_s": 1.0, "measured_s": ours, "met": ours <= 1.0},
        "scaling": scaling,
        "verification_wall_s": verification,
    }
    (out / "bench.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "bench.md").write_text(bench_markdown(report))
    _plot(report, out / "bench.png")
    return report


def _in_subprocess(fmus: dict[str, Path], stop_time: float, step: float) -> float:
    """:func:`raw_loop` in a fresh process: the trivial FMUs carry pythonfmu's stock binary, and a process
    that had loaded both it and ours was seen to abort at exit (heap corruption in pythonfmu's runtime)."""
    code = (
        "import sys; from pathlib import Path; from mwip_cosim.bench import raw_loop; "
        "print(raw_loop({'plant': Path(sys.argv[1]), 'controller': Path(sys.argv[2])}, "
        "float(sys.argv[3]), float(sys.argv[4])))"
    )
    args = [sys.executable, "-c", code, str(fmus["plant"]), str(fmus["controller"]), repr(stop_time), repr(step)]
    p = subprocess.run(args, capture_output=True, text=True, check=True)
    return float(p.stdout.strip().splitlines()[-1])


def _timed(run: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    run()
    return time.perf_counter() - t0


def bench_markdown(report: dict) -> str:
    """The report as Markdown: per-step costs, the goals as ratios, the scaling tables.

    Parameters
    ----------
    report : dict
        A value of :func:`run_bench`.

    Returns
    -------
    str
        The text.
    """
    n, res = report["steps"], report["results"]
    floor = res["raw ctypes loop, same FMUs"]["median_s"]
    lines = [
        f"# Benchmark: {report['stop_time_s']:g} s at h = {report['step_s'] * 1e3:g} ms ({n} steps), "
        f"median of {report['repeats']}",
        "",
        "| what | wall [s] | per step [µs] | against the raw loop on the same FMUs |",
        "|---|---|---|---|",
    ]
    for name, r in res.items():
        lines.append(f"| {name} | {r['median_s']:.3f} | {r['us_per_step']:.1f} | {r['median_s'] / floor:.2f}× |")
    lines += ["", "| goal | measured | met |", "|---|---|---|"]
    for g in report["goals"]:
        target = f"≤ {g['goal']:.2f}×" if g["goal"] >= 1 else f"≥ {1 / g['goal']:.0f}× faster"
        measured = f"{g['ratio']:.2f}×" if g["goal"] >= 1 else f"{1 / g['ratio']:.2f}× faster"
        lines.append(f"| {g['what']} against {g['against']}: {target} | {measured} | {'yes' if g['met'] else 'no'} |")
    w = report["wall_goal"]
    lines.append(
        f"| the scenario in about {w['goal_s']:g} s | {w['measured_s']:.2f} s | {'yes' if w['met'] else 'no'} |"
    )
    fmus_cost = res["raw ctypes loop, same FMUs"]["us_per_step"]
    trivial = res["raw ctypes loop, trivial FMUs"]["us_per_step"]
    math_cost = res["in-process loop, no FMI"]["us_per_step"]
    ours = res["mwip-cosim"]["us_per_step"]
    lines += [
        "",
        "Why a goal is or is not met:",
        "",
        f"- Our master costs {ours - fmus_cost:.1f} µs per step over the raw loop on the same FMUs "
        f"({fmus_cost:.1f} µs): the FMUs are almost all of it.",
        f"- The FMUs' cost is the math ({math_cost:.1f} µs per step in plain Python, measured by the in-process "
        f"loop) plus pythonfmu's FMI bridge ({trivial:.1f} µs for the 7 calls of a step on trivial FMUs, about "
        f"{trivial / 7:.1f} µs per call), plus the adapters. No master can go below their sum with these FMUs: "
        f"{(math_cost + trivial) * n * 1e-6:.2f} s for the scenario, so about 1 s is out of reach for Python FMUs.",
        f"- Against fmpy's `simulate_ssp` ({res['fmpy simulate_ssp']['us_per_step']:.1f} µs): the ratio of two "
        "masters that run the same FMUs is at most (their overhead + FMUs) / (our overhead + FMUs); the FMUs' share "
        "bounds it.",
        f"- libcosim in the calling thread ({res['libcosim']['us_per_step']:.1f} µs) runs its loop in C++ and sits on "
        f"the same floor as ours; with its default worker threads it costs "
        f"{res['libcosim, worker threads']['us_per_step']:.1f} µs, the thread hand-off. We run it in the calling "
        "thread because in a worker thread an FMU error aborts the process (see the README).",
    ]
    for key, label in (("horizon", "stop_time_s"), ("pairs", "pairs"), ("step", "step_s")):
        lines += ["", f"Scaling against {key}:", "", f"| {label} | wall [s] | per step [µs] |", "|---|---|---|"]
        lines += [f"| {r[label]:g} | {r['wall_s']:.3f} | {r['us_per_step']:.1f} |" for r in report["scaling"][key]]
    if report["verification_wall_s"]:
        lines += ["", "| verify profile | wall [s] |", "|---|---|"]
        lines += [f"| {p} | {s:.1f} |" for p, s in report["verification_wall_s"].items()]
    return "\n".join(lines) + "\n"


def _plot(report: dict, path: Path) -> None:
    from .plots import _pyplot

    plt = _pyplot()
    fig, (ax, ax_s) = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    names = list(report["results"])
    costs = [report["results"][k]["us_per_step"] for k in names]
    ax.barh(names, costs, color=[f"C{i}" for i in range(len(names))])
    ax.set(xlabel="cost per communication step [µs]", title="Per-step cost, same FMUs (median)")
    ax.invert_yaxis()
    pairs = report["scaling"]["pairs"]
    unit = report["scaling"]["horizon"][0]["stop_time_s"]
    ax_s.plot([r["pairs"] for r in pairs], [r["wall_s"] for r in pairs], "o-", label=f"pairs ({unit:g} s each)")
    horizon = report["scaling"]["horizon"]
    ax_s.plot(
        [r["stop_time_s"] / unit for r in horizon], [r["wall_s"] for r in horizon], "s-", label=f"horizon / {unit:g} s"
    )
    ax_s.set(xlabel=f"pairs, or horizon in units of {unit:g} s", ylabel="wall [s]", title="Linear scaling")
    ax_s.grid(alpha=0.3)
    ax_s.legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)
