"""The report of ``mwip-cosim crosscheck``: the masters side by side (``crosscheck.md``, ``.json``, ``.png``).

Renders a :class:`~mwip_cosim.interop.crosscheck.CrosscheckReport`; the differences are measured there.
"""

from __future__ import annotations

from pathlib import Path

from mwip_cosim.files import atomic_write_json, atomic_write_text
from mwip_cosim.interop.crosscheck import TOLERANCES, CrosscheckReport
from mwip_cosim.reporting.plots import plot_crosscheck


def _fmt(value: float | None) -> str:
    return "" if value is None else f"{value:.2e}"


def crosscheck_table(report: CrosscheckReport) -> str:
    """The side-by-side table, Markdown: each master's late precision and its differences from ours.

    Parameters
    ----------
    report : CrosscheckReport
        From :func:`~mwip_cosim.interop.crosscheck.crosscheck`.

    Returns
    -------
    str
        The table.
    """
    head = (
        "| master | exchange | late max\\|θb\\| (t ≥ 5 s) [rad] | vs ours | max\\|Δθb\\| [rad] "
        "| max\\|Δθb\\|, t ≥ 5 s [rad] | max\\|Δu\\|, t ≥ 5 s [N·m] | wall [s] | agrees |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for run in report.runs:
        c = run.checks
        rel = c.get("late_rel")
        rows.append(
            f"| {run.master} | {run.exchange} | {run.late:.4e} | "
            f"{'reference' if rel is None else f'{rel:+.2%}'} | {_fmt(c.get('theta_b_all'))} | "
            f"{_fmt(c.get('theta_b_late'))} | {_fmt(c.get('u_late'))} | {run.wall_time:.2f} | "
            + (
                f"not judged: {run.not_judged} |"
                if run.not_judged
                else f"{'no: ' + '; '.join(run.failures) if run.failures else 'yes'} |"
            )
        )
    return "\n".join(rows)


def write_crosscheck(report: CrosscheckReport, out: str | Path) -> None:
    """``crosscheck.json``, ``crosscheck.png`` (theta_b in every master) and ``crosscheck.md``.

    Parameters
    ----------
    report : CrosscheckReport
        The runs of :func:`~mwip_cosim.interop.crosscheck.crosscheck` and their agreement.
    out : str or pathlib.Path
        The directory that holds the run's ``closed_loop.ssp`` (the report refers to it).
    """
    out = Path(out)
    atomic_write_json(out / "crosscheck.json", report.to_json())
    plot_crosscheck({r.master: (r.time, r.signals["plant.theta_b"]) for r in report.runs}, out / "crosscheck.png")
    same = [r.checks["vs_our_jacobi"] for r in report.runs if "vs_our_jacobi" in r.checks]
    text = [
        f"# Cross-check of the closed loop: {report.controller}, 0–{report.stop_time:g} s, h = {report.step:g} s",
        "",
        "The same FMU files in every master; fmpy's, libcosim's and `ssp-named-set` run the SSP package "
        "`closed_loop.ssp` written beside this file, as their users load it (`ssp-named-set`: our master with "
        "exactly one parameter set applied, selected by its name); `container` runs `MwipClosedLoop.fmu` "
        "(the loop as one FMU, `mwip-cosim export-fmu`, written beside this file) in fmpy's `simulate_fmu`. "
        "`real-only`, `zeroed-inputs` and `zeroed-inputs-jacobi` are masters of our own (`mwip_cosim.interop.peers`) "
        "that do as some tools do: read every output with fmi2GetReal; write 0 to every input before "
        "initialization and pass the plant's outputs only from the first step on.",
        "Every difference is measured against our Gauss-Seidel run (`mwip-cosim`).",
        "",
        crosscheck_table(report),
        "",
        "Jacobi masters (libcosim, fmpy's `simulate_ssp`) give the plant the torque computed one step earlier: "
        "a delay of h, which moves the transient and hardly the late precision. fmpy's master also feeds 0.0 "
        "to every input at the first step; the controller has fixed its initial values at "
        "`fmi2ExitInitializationMode` by then, from its input start values (bound in the SSP to the plant's "
        "initial state). After zeros before initialization, the controller takes x(0) again at its first step "
        "when its inputs have changed by then to values not all zero (Gauss-Seidel with the plant stepped first); "
        "a Jacobi master of that kind passes the plant's outputs only after that first step, so the controller "
        "designs from x(0) = 0: it is reported, not judged.",
        "",
        f"Tolerances: late precision within {TOLERANCES['late_rel']:.0%}; max|Δθb| ≤ {TOLERANCES['theta_b_all']:g} "
        f"rad over the run and ≤ {TOLERANCES['theta_b_late']:g} rad after 5 s; libcosim against our Jacobi run "
        f"≤ {TOLERANCES['same_algorithm']:g} in every signal"
        + (f" (measured {same[0]:.1e})" if same else "")
        + "; `zeroed-inputs` to the late checks only (its first torque comes from the zeros, which moves the "
        "transient).",
        "",
        "![θb in every master](crosscheck.png)",
        "",
    ]
    atomic_write_text(out / "crosscheck.md", "\n".join(text))
