"""The report of ``mwip-cosim bench``: ``bench.md`` (costs, goals and why, the C host, scaling) and ``bench.png``.

Renders :meth:`~mwip_cosim.studies.bench.BenchReport.to_json` (so also a ``bench.json`` read back); the
derived figures come from its ``analysis``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mwip_cosim.files import atomic_savefig, atomic_write_json, atomic_write_text
from mwip_cosim.reporting.plots import pyplot
from mwip_cosim.scenario import PAPER_STEP, PAPER_STOP_TIME
from mwip_cosim.studies.bench import C_HOST_CALLS, CALLS_PER_STEP, OTHER_RUNTIME, RUNTIMES, measure_bench


def write_bench(report: dict, out: str | Path) -> None:
    """``bench.json``, ``bench.md`` and ``bench.png`` in ``out``.

    Parameters
    ----------
    report : dict
        :meth:`~mwip_cosim.studies.bench.BenchReport.to_json`.
    out : str or pathlib.Path
        Output directory.
    """
    out = Path(out)
    atomic_write_json(out / "bench.json", report, newline=True)
    atomic_write_text(out / "bench.md", bench_markdown(report))
    _plot(report, out / "bench.png")


def bench_markdown(report: dict) -> str:
    """The report as Markdown: per-step costs, the goals, the C host's measurements, the scaling tables.

    Parameters
    ----------
    report : dict
        :meth:`~mwip_cosim.studies.bench.BenchReport.to_json` (a value of
        :func:`run_bench`, or ``bench.json`` read back).

    Returns
    -------
    str
        The text.
    """
    n, res, a = report["steps"], report["results"], report["analysis"]
    lines = [
        f"# Benchmark: {report['stop_time_s']:g} s at h = {report['step_s'] * 1e3:g} ms ({n} steps), "
        f"median of {report['repeats']}",
        "",
        "| what | wall [s] | per step [µs] | against the raw loop on the same FMUs |",
        "|---|---|---|---|",
    ]
    for name, r in res.items():
        lines.append(f"| {name} | {r['median_s']:.3f} | {r['us_per_step']:.1f} | {a['against_raw_loop'][name]:.2f}× |")
    c = report["c_host"]
    stock_call = {f"C host {label}, our runtime": c["calls"]["stock"][k] for k, label in C_HOST_CALLS}
    lines += ["", "| goal | measured | met |", "|---|---|---|"]
    for g in report["goals"]:
        if g["against"] is None:
            what = f"{g['what']}: ≤ {g['goal']:g} µs per call"
            measured = f"{g['value']:.2f} µs (stock: {stock_call[g['what']]:.2f} µs)"
        elif g["goal"] >= 1:
            what, measured = f"{g['what']} against {g['against']}: ≤ {g['goal']:.2f}×", f"{g['ratio']:.2f}×"
        else:
            what = f"{g['what']} against {g['against']}: ≥ {1 / g['goal']:.0f}× faster"
            measured = f"{1 / g['ratio']:.2f}× faster"
        lines.append(f"| {what} | {measured} | {'yes' if g['met'] else 'no'} |")
    w = report["wall_goal"]
    lines.append(
        f"| the scenario in about {w['goal_s']:g} s | {w['measured_s']:.2f} s | {'yes' if w['met'] else 'no'} |"
    )
    fmus_cost = res["raw ctypes loop, same FMUs"]["us_per_step"]
    trivial = res["raw ctypes loop, trivial FMUs"]["us_per_step"]
    layers = a["split_us_per_step"]["mwip-cosim"]
    plain = res["in-process loop, no FMI"]["us_per_step"]
    lines += [
        "",
        "Why a goal is or is not met:",
        "",
        f"- Our master costs {a['master_overhead_us_per_step']:.1f} µs per step over the raw loop on the same FMUs "
        f"({fmus_cost:.1f} µs): the FMUs are almost all of it.",
        f"- The FMUs' cost is the math ({layers['math']:.1f} µs per step, their compiled core; the same math in plain "
        f"Python, the in-process loop, {plain:.1f} µs), the adapters ({layers['adapters']:.1f} µs) and the FMI "
        f"bridge, our runtime called through ctypes ({layers['bridge']:.1f} µs for the {CALLS_PER_STEP} calls of a "
        f"step, about {layers['bridge'] / CALLS_PER_STEP:.1f} µs per call; {trivial:.1f} µs for the whole loop on "
        f"trivial FMUs). No Python master goes below the raw loop with these FMUs: {a['python_floor_s']:.2f} s for "
        "the scenario (the split below).",
        f"- Against fmpy's `simulate_ssp` ({res['fmpy simulate_ssp']['us_per_step']:.1f} µs): the ratio of two "
        "masters that run the same FMUs is at most (their overhead + FMUs) / (our overhead + FMUs); the FMUs' share "
        "bounds it.",
        f"- libcosim in the calling thread ({res['libcosim']['us_per_step']:.1f} µs) runs its loop in C++ and sits on "
        f"the same floor as ours; with its default worker threads it costs "
        f"{res['libcosim, worker threads']['us_per_step']:.1f} µs, the thread hand-off. We run it in the calling "
        "thread because in a worker thread an FMU error aborts the process (see the README).",
        _c_host_why(report),
    ]
    lines += _split_markdown(report)
    lines += _stepping_markdown(report)
    lines += _integrator_markdown(report)
    lines += _c_host_markdown(report)
    for key, label in (("horizon", "stop_time_s"), ("pairs", "pairs"), ("step", "step_s")):
        lines += ["", f"Scaling against {key}:", "", f"| {label} | wall [s] | per step [µs] |", "|---|---|---|"]
        lines += [f"| {r[label]:g} | {r['wall_s']:.3f} | {r['us_per_step']:.1f} |" for r in report["scaling"][key]]
    eff = report.get("sweep_efficiency")
    if eff:
        w = eff["workers"]
        lines += [
            "",
            f"The sweep's parallel efficiency: {eff['samples']} samples of {eff['stop_time_s']:g} s (TSMC-NDO) on a "
            f"LocalCluster of 1 and of {w} workers, from the workers' start (the cluster's start excluded; shipping "
            "the FMUs, every task and gathering the results included); the client and the scheduler share the cores.",
            "",
            "| workers | wall [s] |",
            "|---|---|",
            *(f"| {k} | {v:.2f} |" for k, v in eff["wall_s"].items()),
            "",
            f"Efficiency T(1) / ({w} T({w})) = {eff['efficiency']:.1%} (goal ≥ {eff['goal']:.0%}: "
            f"{'met' if eff['met'] else 'not met'}); samples with an error: {eff['failed']}.",
        ]
    if report["verification_wall_s"]:
        lines += ["", "| verify profile | wall [s] |", "|---|---|"]
        lines += [f"| {p} | {s:.1f} |" for p, s in report["verification_wall_s"].items()]
    return "\n".join(lines) + "\n"


def _split_markdown(report: dict) -> list[str]:
    """The per-step cost of each master split into its layers (:mod:`mwip_cosim.studies.step_cost`)."""
    rows = report["analysis"]["split_us_per_step"]

    def cell(value: float | None) -> str:
        return "—" if value is None else f"{value:.1f}"

    return [
        "",
        "Where a step's time goes [µs per step], each layer the difference of two runs with and without it: "
        "**math** the FMUs' core objects alone (their compiled core, where the FMU carries one for this Python), "
        "**adapters** their Python slaves called directly minus the math, **bridge** the raw ctypes loop through "
        "the FMUs' binaries minus the direct calls (ctypes, our runtime's C, the Python calls it makes), "
        "**master** the whole master minus the raw loop. fmpy's SSP master and libcosim run the same FMUs; the "
        "trivial FMUs have no math (pythonfmu's own accessors are their adapters).",
        "",
        "| master | math | adapters | bridge | master | total |",
        "|---|---|---|---|---|---|",
        *(
            f"| {name} | {cell(r['math'])} | {cell(r['adapters'])} | {cell(r['bridge'])} | {cell(r['master'])} "
            f"| {r['total']:.1f} |"
            for name, r in rows.items()
        ),
        "",
        "A negative master (libcosim in its calling thread) calls the FMUs from compiled code, without ctypes: its "
        "bridge is cheaper than the raw loop's.",
    ]


def _stepping_markdown(report: dict) -> list[str]:
    """The stepping goal against another build, when it was measured (``bench --against``)."""
    s = report.get("stepping")
    if not s:
        return []
    lines = [
        "",
        f"`mwip-cosim simulate` as a whole process, {report['stop_time_s']:g} s at {report['step_s'] * 1e3:g} ms, "
        f"this build and another side by side (alternating, median of {report['repeats']}): the time until the "
        "result file is written, minus that of a 10-step run of the same process.",
        "",
        "| build | command | full run [s] | 10 steps [s] | stepping [s] | exit statuses |",
        "|---|---|---|---|---|---|",
    ]
    for key in ("ours", "ours, CSV in-process", "other"):
        r = s[key]
        statuses = ", ".join(sorted({str(x) for x in r["exit_statuses"]}))
        lines.append(
            f"| {key} | `{r['command']}` | {min(r['long_s']):.3f}–{max(r['long_s']):.3f} "
            f"| {min(r['short_s']):.3f}–{max(r['short_s']):.3f} | {r['stepping_s']:.3f} | {statuses} |"
        )
    lines += [
        "",
        f"Speedup of the stepping: {s['speedup']:.2f}× (ours over the other build's: {s['ratio']:.2f}×, goal "
        f"≤ {s['goal']:.2f}×: {'met' if s['met'] else 'not met'}); {s['speedup_csv_in_process']:.2f}× with our CSV "
        "written in-process at the end, as the other build writes it (the rest is the helper process writing it on "
        "another core while the run steps).",
    ]
    return lines


def _integrator_markdown(report: dict) -> list[str]:
    """The integrator study (:mod:`mwip_cosim.studies.integrator`): RK4 and RK3 against a fine reference."""
    r = report.get("integrator")
    if not r:
        return []
    ours = report["analysis"]["split_us_per_step"]["mwip-cosim"]["total"]
    saving = r["rk3_saving_us_in_fmu"]
    lines = [
        "",
        f"The plant's integrator: the paper's loop in-process ({r['stop_time_s']:g} s at {r['step_s'] * 1e3:g} ms, "
        f"substeps of {r['fmu_substep_s'] * 1e3:g} ms) with RK4 (the FMU's) and Kutta's RK3, against RK4 in "
        f"substeps of {r['fine_substep_s'] * 1e6:g} µs on the same sample-and-hold (late max abs theta_b "
        f"{r['fine']['late_max_abs_theta_b']:.6e} rad).",
        "",
        "| rule | late max abs theta_b [rad] | against fine | max abs Δtheta_b [rad] | max abs Δtheta_w [rad] "
        "| Δtheta_w(end) [rad] | plant step, plain Python [µs] |",
        "|---|---|---|---|---|---|---|",
    ]
    for rule in ("RK4", "RK3"):
        x = r[rule]
        lines.append(
            f"| {rule} | {x['late_max_abs_theta_b']:.9e} | {x['late_relative_to_fine']:+.1e} "
            f"| {x['max_abs_dtheta_b']:.1e} | {x['max_abs_dtheta_w']:.1e} | {x['theta_w_end_minus_fine']:+.1e} "
            f"| {x['us_per_plant_step']:.2f} |"
        )
    lines += [
        "",
        f"RK3 costs {r['rk3_over_rk4_cost']:.2f}× RK4's plant step in plain Python. The plant FMU's own RK4 step "
        f"(its compiled core) costs {r['fmu_rk4_us_per_plant_step']:.2f} µs: RK3 would save about {saving:.2f} µs "
        f"of the {ours:.1f} µs of a step of our master ({saving / ours:.1%}; an estimate: the plain-Python ratio "
        "applied to the compiled step, RK3 is not compiled).",
    ]
    return lines


def _c_host_why(report: dict) -> str:
    c, a = report["c_host"], report["analysis"]
    ours, stock = c["calls"]["ours"], c["calls"]["stock"]
    per_step = a["c_host_loop_us_per_step"]
    return (
        f"- In the C host, our runtime's own cost on trivial FMUs is {ours['getReal4_us']:.2f} µs for getReal of 4, "
        f"{ours['setReal1_us']:.2f} µs for setReal of 1 and {ours['doStep_us']:.2f} µs for doStep (stock: "
        f"{stock['getReal4_us']:.2f}, {stock['setReal1_us']:.2f}, {stock['doStep_us']:.2f} µs): the call into the "
        f"slave's Python method and back, nothing else. The scenario's loop costs {per_step['ours']:.1f} µs per step "
        f"with our runtime and {per_step['stock']:.1f} µs with the stock one. The FMUs' Python code is the same in "
        f"both, so the {a['c_host_loop_gap_us']:.1f} µs between them are the two runtimes' cost of the 6 "
        f"calls of a step (the single-call differences above suggest about {a['c_host_calls_gap_us']:.0f} µs); "
        "the math, paid by both, bounds the ratio."
    )


def _c_host_markdown(report: dict) -> list[str]:
    c, a = report["c_host"], report["analysis"]
    lines = [
        "",
        f"C host (`fmi_host`, no Python in its process), median of {report['repeats']}: our runtime with PATH only; "
        "pythonfmu 0.7's stock runtime with libpython preloaded, on FMUs built from the same sources for this "
        "comparison only.",
        "",
        f"| single call, trivial plant ({c['calls_per_measurement']} calls) | our runtime [µs] | stock runtime [µs] "
        "| stock / ours |",
        "|---|---|---|---|",
    ]
    ours, stock = c["calls"]["ours"], c["calls"]["stock"]
    ratio = a["c_host_stock_over_ours"]
    lines += [f"| {label} | {ours[k]:.3f} | {stock[k]:.3f} | {ratio[k]:.1f}× |" for k, label in C_HOST_CALLS]
    other, against = c["calls"].get("other"), a.get("c_host_ours_over_other")
    if other and against:
        lines += [
            "",
            "Beside the other build's runtime (`bench --against`), on our trivial plant with its binary in place of "
            "ours, so that the runtime is all that differs:",
            "",
            "| single call | our runtime [µs] | the other build's runtime [µs] | ours / other |",
            "|---|---|---|---|",
        ]
        lines += [f"| {label} | {ours[k]:.3f} | {other[k]:.3f} | {against[k]:.2f}× |" for k, label in C_HOST_CALLS]
    lines += [
        "",
        f"| the loop, {report['stop_time_s']:g} s at {report['step_s'] * 1e3:g} ms | wall [s] | per step [µs] "
        "| late max abs theta_b [rad] | theta_b(end) [rad] | exit statuses |",
        "|---|---|---|---|---|---|",
    ]
    for key, label in (*RUNTIMES, OTHER_RUNTIME):
        if key not in c["loop"]:
            continue
        r = c["loop"][key]
        statuses = ", ".join(str(s) for s in r["exit_statuses"])
        lines.append(
            f"| {label} | {r['wall_s']:.3f} | {a['c_host_loop_us_per_step'][key]:.1f} "
            f"| {r['late_max_abs_theta_b']:.9e} | {r['theta_b_end']:.9e} | {statuses} |"
        )
    lines += [
        "",
        f"The late errors of the two runtimes differ by {c['late_max_abs_theta_b_relative_difference']:.1e} "
        f"(relative), the final angles by {c['theta_b_end_relative_difference']:.1e}.",
    ]
    aborted = a["c_host_stock_exit_statuses"]
    if aborted:
        lines.append(
            f"Stock runs exited with {', '.join(map(str, aborted))} (SIGABRT) after complete output: the stock "
            "runtime aborts at process exit (heap corruption in its library destructor); their numbers are kept."
        )
    return lines


def _plot(report: dict, path: Path) -> None:
    """``bench.png``: the per-step cost of every master, and the linear scaling against pairs and horizon."""
    plt = pyplot()
    fig, (ax, ax_s) = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    names = list(report["results"])
    costs = [report["results"][k]["us_per_step"] for k in names]
    ax.barh(names, costs, color=[f"C{i}" for i in range(len(names))])
    ax.set(xlabel="cost per communication step [µs]", title="Per-step cost (median)")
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
    atomic_savefig(fig, path, 110)


def run_bench(
    fmus_dir: str | Path,
    out: str | Path = "reports/perf",
    repeats: int = 3,
    stop_time: float = PAPER_STOP_TIME,
    step: float = PAPER_STEP,
    verify_profiles: tuple[str, ...] = (),
    progress: Callable[[str], None] | None = None,
    sweep_samples: int = 64,
    sweep_stop_time: float = 10.0,
    against: tuple[str, str] | None = None,
) -> dict:
    """:func:`~mwip_cosim.studies.bench.measure_bench`, then write ``bench.json``, ``bench.md``, ``bench.png``.

    Parameters
    ----------
    fmus_dir, repeats, stop_time, step, verify_profiles, progress, sweep_samples, sweep_stop_time, against
        As for :func:`~mwip_cosim.studies.bench.measure_bench`.
    out : str or pathlib.Path, optional
        Output directory.

    Returns
    -------
    dict
        The measurements, as written to ``bench.json`` (:meth:`BenchReport.to_json`).
    """
    # The study measures, this module writes.
    report = measure_bench(
        fmus_dir, repeats, stop_time, step, verify_profiles, progress, sweep_samples, sweep_stop_time, against
    ).to_json()
    write_bench(report, out)
    return report
