"""The report of ``mwip-cosim paper``: figures 2-6, trajectories, metrics, the studies, summaries.

Renders a :class:`~mwip_cosim.studies.paper.PaperResult`; every number shown is computed there.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from mwip_cosim.build import ensure_fmus
from mwip_cosim.files import atomic_write_json, atomic_write_text
from mwip_cosim.master import CosimError, CosimResult, write_csv
from mwip_cosim.reporting.plots import plot_closed_loop, plot_comparison, plot_late_error, plot_study
from mwip_cosim.reporting.progress import progress as progress_bar
from mwip_cosim.scenario import PAPER, PAPER_STEP, PAPER_STOP_TIME
from mwip_cosim.studies.paper import (
    CONTROLLERS,
    DEFAULT_FMUS,
    DEFAULT_OUT,
    LABELS,
    STABLE_LATE_ERROR,
    STUDY_PHI,
    STUDY_RUNS,
    PaperResult,
    PaperRunError,
    paper_scenario,
    paper_studies,
)

#: Figs. 2-5 of the paper: file, column, axis label, unit, title.
FIGURES = (
    ("fig2_theta_b.png", "theta_b", r"$\theta_b$", "rad", "Fig. 2: body inclination angle"),
    ("fig3_omega_b.png", "omega_b", r"$\dot\theta_b$", "rad/s", "Fig. 3: body angular velocity"),
    ("fig4_omega_w.png", "omega_w", r"$\dot\theta_w$", "rad/s", "Fig. 4: wheel angular velocity"),
    ("fig5_u.png", "u", "$u$", "N·m", "Fig. 5: control torque"),
)

#: The axis of the studies' figures.
_LATE_AXIS = r"late max $|\theta_b|$, t ≥ 5 s [rad]"


def write_trajectories(out: str | Path, runs: dict[str, CosimResult]) -> dict[str, Path]:
    """Each co-simulation as ``out/CONTROLLER.csv`` (a partial one too).

    Parameters
    ----------
    out : str or pathlib.Path
        Output directory.
    runs : dict of str to CosimResult
        Controller to its run.

    Returns
    -------
    dict of str to pathlib.Path
        The files written.
    """
    return {c: r.write_csv(Path(out) / f"{c}.csv") for c, r in runs.items()}


def write_scenario(result: PaperResult, out: str | Path) -> None:
    """The scenario's files: trajectories, references, Figs. 2-6, the closed loop, ``metrics.json``/``.md``.

    Parameters
    ----------
    result : PaperResult
        From :func:`~mwip_cosim.studies.paper.paper_scenario`.
    out : str or pathlib.Path
        Output directory.
    """
    out = Path(out)
    write_trajectories(out, result.runs)
    t, step = result.time, result.step
    for name, ref in (("reference.csv", result.reference), ("reference_tsmc.csv", result.reference_tsmc)):
        write_csv(out / name, ["time", *ref], np.column_stack([t, *ref.values()]))
    cols = {c: result.columns(c) for c in CONTROLLERS}
    runs = {LABELS[c]: (t, cols[c]) for c in CONTROLLERS}
    for name, key, label, unit, title in FIGURES:
        plot_comparison(runs, key, label, unit, f"{title}, paper scenario, h = {step * 1e3:g} ms", out / name)
    plot_late_error(
        t, cols["tsmc"]["theta_b"], t, cols["tsmc-ndo"]["theta_b"], out / "fig6_tracking_error.png",
        label=LABELS["tsmc"], ref_label=LABELS["tsmc-ndo"],
        title=rf"Fig. 6: $\theta_b$ tracking error, TSMC against TSMC-NDO, 5-{result.stop_time:g} s",
    )  # fmt: skip
    ours = f"co-simulation, h = {step * 1e3:g} ms"
    plot_closed_loop(
        {ours: (t, cols["tsmc-ndo"]), "continuous-time reference": (t, result.reference)},
        out / "closed_loop.png",
        title=f"TSMC-NDO, paper scenario: {_initial_and_disturbance()}",
    )
    plot_late_error(t, cols["tsmc-ndo"]["theta_b"], t, result.reference["theta_b"], out / "theta_b_late.png")
    atomic_write_json(out / "metrics.json", result.metrics)
    atomic_write_text(out / "metrics.md", metrics_markdown(result.metrics))


def write_studies(result: PaperResult, out: str | Path) -> None:
    """The studies' files: ``step_study.png``/``.json``, ``phi_study.png``/``.json``.

    Parameters
    ----------
    result : PaperResult
        With its studies (:func:`~mwip_cosim.studies.paper.paper_studies`).
    out : str or pathlib.Path
        Output directory.
    """
    out, study, phi = Path(out), result.step_study, result.phi_study
    plot_study(
        {
            LABELS[c]: ([r["step_ms"] for r in s["steps"]], [r["late_max_abs_theta_b"] for r in s["steps"]])
            for c, s in study.items()
        },
        "communication step h [ms]",
        _LATE_AXIS,
        "Precision against the communication step (dotted: continuous time)",
        out / "step_study.png",
        hlines={f"{LABELS[c]}, continuous time": s["continuous_time_late_max_abs_theta_b"] for c, s in study.items()},
    )
    atomic_write_json(out / "step_study.json", study)
    plot_study(
        {LABELS[c]: ([r["phi"] for r in rows], [r["late_max_abs_theta_b"] for r in rows]) for c, rows in phi.items()},
        r"boundary layer $\phi$ [rad/s]",
        _LATE_AXIS,
        f"Precision against the boundary layer, h = {result.step * 1e3:g} ms",
        out / "phi_study.png",
    )
    atomic_write_json(out / "phi_study.json", phi)


def write_summary(result: PaperResult, out: str | Path) -> dict:
    """``summary.json``, ``summary.md`` and ``README.md``, after the other files (which the summary lists).

    Parameters
    ----------
    result : PaperResult
        The scenario, with or without its studies.
    out : str or pathlib.Path
        Output directory.

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    out = Path(out)
    # Every result file in the directory, as a reader finds it (an earlier run's studies included).
    files = sorted(p.name for p in out.iterdir() if p.suffix in (".csv", ".png", ".json") and p.name != "summary.json")
    summary = result.summary(files + ["summary.json", "summary.md", "README.md"])
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "summary.md", _summary_markdown(summary))
    atomic_write_text(out / "README.md", _paper_readme(summary))
    return summary


def metrics_markdown(metrics: dict) -> str:
    """The metrics table (``metrics.md``), one row per controller and reference.

    Parameters
    ----------
    metrics : dict
        :attr:`~mwip_cosim.studies.paper.PaperResult.metrics`.

    Returns
    -------
    str
        The Markdown table.
    """
    rows = [
        "| controller | max abs θb, t ≥ 5 s [rad] | IAE θb [rad·s] | ISE θb [rad²·s] | RMS θb 5–30 s [rad] "
        "| max abs u [N·m] | ∫u² dt [N²m²s] | TV(u)/s [N·m/s] | θ̇w at end [rad/s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in metrics.items():
        rows.append(
            f"| {name} | {m['late_max_abs_theta_b']:.3e} | {m['IAE_theta_b']:.4f} | {m['ISE_theta_b']:.3e} "
            f"| {m['RMS_theta_b_late']:.3e} | {m['max_abs_u']:.1f} | {m['int_u2']:.4g} | {m['TV_u_per_s']:.1f} "
            f"| {m['omega_w_end']:.4f} |"
        )
    return "\n".join(rows) + "\n"


def _initial_and_disturbance() -> str:
    """The scenario's start and disturbance as the reports state them (the paper's: the FMUs' defaults)."""
    theta_b0 = f"{PAPER.theta_b0_deg:g}".replace("-", "−")  # a typeset minus, as in the paper
    return f"θb(0) = {theta_b0}°, τex = {PAPER.disturbance_text(unicode=True)}"


def _summary_markdown(summary: dict) -> str:
    """``summary.md``: TSMC-NDO against its continuous-time reference, and the metrics of every controller."""
    m, scenario = summary["metrics"], summary["scenario"]
    step, stop_time = scenario["step"], scenario["stop_time"]
    return (
        "# Paper scenario (plant FMU + controller FMUs)\n\n"
        f"{_initial_and_disturbance()}, 0–{stop_time:g} s, h = {step * 1e3:g} ms, Gauss-Seidel.\n\n"
        "TSMC-NDO against its continuous-time reference:\n\n"
        "| measure | co-simulation | continuous-time reference |\n|---|---|---|\n"
        f"| max abs θb over t ≥ 5 s [rad] | {m['late_max_abs_theta_b']:.3e} "
        f"| {m['late_max_abs_theta_b_reference']:.3e} |\n"
        f"| ratio | {m['late_ratio_to_reference']:.2f} | 1 |\n"
        f"| max abs (θb − θb,ref) over 0–{stop_time:g} s [rad] | {m['max_abs_theta_b_error_vs_reference']:.3e} | |\n"
        f"| fallen | {'yes' if m['fallen'] else 'no'} | |\n\n"
        "All controllers:\n\n" + metrics_markdown(summary["controllers"]) + "\nSee `README.md` here for the "
        "figures set beside what the paper says.\n"
    )


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def _paper_readme(summary: dict) -> str:
    """``README.md`` of the report: each figure beside what the paper says, then the two studies."""
    c, found = summary["controllers"], summary["findings"]
    step, stop_time = summary["scenario"]["step"], summary["scenario"]["stop_time"]
    late = found["late_max_abs_theta_b"]
    u0 = f"{c['lqr'].get('u0', float('nan')):.1f}"
    lines = [
        "# The paper's simulation study, reproduced through the FMUs",
        "",
        f"Scenario of Section 4: {_initial_and_disturbance()}, 0–{stop_time:g} s, h = {step * 1e3:g} ms, "
        "plant FMU with each controller FMU. Trajectories: `lqr.csv`, `tsmc.csv`, `tsmc-ndo.csv`; "
        "continuous-time references `reference.csv` (TSMC-NDO) and `reference_tsmc.csv`. Metrics: `metrics.md`.",
        "",
        "| figure | what the paper says | what we measure | agree? |",
        "|---|---|---|---|",
        f"| `fig2_theta_b.png` (Fig. 2) | LQR is worst; TSMC and TSMC-NDO converge | late max abs θb: LQR "
        f"{late['lqr']:.3g} rad, TSMC {late['tsmc']:.3g} rad, TSMC-NDO {late['tsmc-ndo']:.3g} rad | "
        f"{_yes(found['fig2_agrees'])} |",
        "| `fig3_omega_b.png` (Fig. 3) | the body rate settles for TSMC and TSMC-NDO | see figure | by inspection |",
        f"| `fig4_omega_w.png` (Fig. 4) | θ̇w converges (Theorem 3) | θ̇w at {stop_time:g} s: "
        f"LQR {c['lqr']['omega_w_end']:.3g}, "
        f"TSMC {c['tsmc']['omega_w_end']:.3g}, TSMC-NDO {c['tsmc-ndo']['omega_w_end']:.3g} rad/s: still decaying "
        f"(time constant Q/Dw ≈ 12 s) | partly: not converged at {stop_time:g} s |",
        f"| `fig5_u.png` (Fig. 5) | LQR starts at about −168 N·m | u(0) = LQR "
        f"{u0} N·m; max abs u: LQR {c['lqr']['max_abs_u']:.0f}, TSMC {c['tsmc']['max_abs_u']:.0f}, "
        f"TSMC-NDO {c['tsmc-ndo']['max_abs_u']:.0f} N·m | yes for u(0) |",
        f"| `fig6_tracking_error.png` (Fig. 6) | TSMC keeps the disturbance's effect within ±0.015 rad; TSMC-NDO "
        f"reduces it markedly | late max abs θb: TSMC {late['tsmc']:.3g} rad (on the ±0.015 axis), TSMC-NDO "
        f"{late['tsmc-ndo']:.3g} rad ({found['tsmc_over_tsmc_ndo']:.0f}× smaller) | {_yes(found['fig6_agrees'])} |",
        "",
        "The TSMC baseline is our reconstruction of ref. [14] (the paper gives its parameters, not its law), so "
        "its curves are ours, not the paper's. Chattering (total variation of u per second, `metrics.md`): "
        f"LQR {c['lqr']['TV_u_per_s']:.0f}, TSMC {c['tsmc']['TV_u_per_s']:.0f}, "
        f"TSMC-NDO {c['tsmc-ndo']['TV_u_per_s']:.0f} N·m/s.",
        "",
    ]
    study, phi = summary["step_study"], summary["phi_study"]
    if study:
        lines += ["## Communication step (`step_study.png`, `step_study.json`)", ""]
        for k, s in study.items():
            rows = ", ".join(f"{r['step_ms']:g} ms: {r['late_max_abs_theta_b']:.2e}" for r in s["steps"])
            big = s["largest_stable_step_s"]
            lines.append(
                f"- {LABELS[k]}: late max abs θb {rows} rad (continuous time "
                f"{s['continuous_time_late_max_abs_theta_b']:.2e}); largest stable step "
                f"{'n/a' if big is None else f'{big * 1e3:.1f} ms'} (stable: no fall and late error "
                f"< {STABLE_LATE_ERROR} rad)."
            )
        lines += [
            "",
            "Co-simulation samples and holds: a tool that runs these FMUs at a larger step than shown here loses "
            "the precision, then the balance.",
            "",
        ]
    if phi:
        lines += [
            "## Boundary layer (`phi_study.png`, `phi_study.json`)",
            "",
            "The paper claims that TSMC-NDO stays precise with a large φ while TSMC needs a small φ.",
            "",
        ]
        for k, rows in phi.items():
            lines.append(
                f"- {LABELS[k]}: " + ", ".join(f"φ = {r['phi']:g}: {r['late_max_abs_theta_b']:.2e} rad" for r in rows)
            )
        growth = found["phi_growth"]
        verdict = "supports the claim" if found["phi_supports_claim"] else "does not support the claim as stated"
        lines += [
            "",
            f"From φ = {STUDY_PHI[0]:g} to {STUDY_PHI[-1]:g} the late error grows {growth['tsmc-ndo']:.1f}× for "
            f"TSMC-NDO and {growth['tsmc']:.1f}× for TSMC; at φ = {STUDY_PHI[-1]:g} TSMC-NDO is "
            f"{found['phi_tsmc_over_tsmc_ndo_at_largest']:.0f}× more precise. This {verdict}.",
            "",
        ]
    return "\n".join(lines)


def run_paper(
    out: str | Path = DEFAULT_OUT,
    fmus_dir: str | Path = DEFAULT_FMUS,
    step: float = PAPER_STEP,
    stop_time: float = PAPER_STOP_TIME,
    progress: Callable[[float], None] | None = None,
    quiet: bool = False,
    studies: bool = True,
) -> dict:
    """``mwip-cosim paper``: build the FMUs if needed, run the paper's scenario and studies, write their report.

    The runs are :mod:`mwip_cosim.studies.paper`'s; the report is figures 2-6, trajectories, metrics,
    studies and summaries.

    Parameters
    ----------
    out : str or pathlib.Path, optional
        Output directory (default ``reports/paper``).
    fmus_dir : str or pathlib.Path, optional
        FMU directory; the FMUs are built there if missing or stale.
    step, stop_time, progress
        As for :func:`~mwip_cosim.studies.paper.paper_scenario`.
    quiet : bool, optional
        No build lines and no progress bar for the studies.
    studies : bool, optional
        Also run the communication-step and boundary-layer studies (a few minutes).

    Returns
    -------
    dict
        The summary also written to ``out/summary.json``.

    Raises
    ------
    CosimError
        If a co-simulation stops early (the scenario's partial trajectory is written as ``out/CONTROLLER.csv``).
    """
    # Studies compute, this module writes. The scenario's report is written before the studies run, so
    # that it is there even if they fail.
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmus = ensure_fmus(fmus_dir, quiet=quiet)
    try:
        result = paper_scenario(fmus, step, stop_time, progress)
    except PaperRunError as exc:
        paths = write_trajectories(out, exc.finished | {exc.controller: exc.result})
        raise CosimError(f"{exc} (partial result in {paths[exc.controller]})") from None
    write_scenario(result, out)
    if studies:
        with progress_bar("studies", STUDY_RUNS, enabled=not quiet) as tick:
            paper_studies(result, fmus, tick)
        write_studies(result, out)
    return write_summary(result, out)
