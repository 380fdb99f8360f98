"""The report of ``mwip-cosim sweep``: ``report.md``, ``success_region.png``, ``precision_histogram.png``.

Renders a :class:`~mwip_cosim.studies.sweep.SweepSummary` and plots the table's samples.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mwip_cosim.files import atomic_savefig, atomic_write_text
from mwip_cosim.reporting.plots import pyplot
from mwip_cosim.scenario.box import DEFAULT_BOX
from mwip_cosim.studies.sweep import SweepSummary, summarize

if TYPE_CHECKING:
    import pandas as pd

#: The parameter planes of the success region, drawn where both are sampled.
PLANES = (("mb", "theta_b0"), ("tau_ex_amplitude", "tau_ex_omega"), ("l", "Ib"), ("mb", "tau_ex_amplitude"))


def _plot_success_region(summary: SweepSummary, frame: pd.DataFrame, path: Path) -> None:
    """Balanced and fallen samples over pairs of parameters, one row of panels per controller."""
    plt, box = pyplot(), summary.box
    pairs = [(a, b) for a, b in PLANES if a in box and b in box]
    controllers = list(summary.controllers)
    fig, axes = plt.subplots(
        len(controllers),
        len(pairs),
        figsize=(4 * len(pairs), 3.4 * len(controllers)),
        squeeze=False,
        constrained_layout=True,
    )
    for i, c in enumerate(controllers):
        sub = frame[frame["controller"] == c]
        for j, (a, b) in enumerate(pairs):
            ax = axes[i][j]
            ok = sub["success"].astype(bool)
            ax.scatter(sub[a][ok], sub[b][ok], s=14, c="C2", label="balanced")
            ax.scatter(sub[a][~ok], sub[b][~ok], s=18, c="C3", marker="x", label="fell or failed")
            ax.set(xlabel=f"{a} [{box[a][3]}]", ylabel=f"{b} [{box[b][3]}]", title=c)
            ax.legend(fontsize=7)
    atomic_savefig(fig, path, 100)


def _plot_precision_histogram(summary: SweepSummary, frame: pd.DataFrame, path: Path) -> None:
    """Histograms of the late error of the balanced runs, per controller (log scale)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for c in summary.controllers:
        late = frame[(frame["controller"] == c) & frame["success"].astype(bool)]["late_max_abs_theta_b"].dropna()
        if len(late):
            ax.hist(np.log10(late), bins=20, alpha=0.6, label=c)
    ax.set(xlabel="log10 late max|theta_b| over t >= 5 s [rad]", ylabel="samples", title="Precision")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no balanced run reached t = 5 s", ha="center", transform=ax.transAxes)
    atomic_savefig(fig, path, 100)


def _markdown(summary: SweepSummary) -> str:
    """``report.md``: the box, the controllers side by side, the failures, the two figures."""
    box = summary.box
    lines = [
        f"# Robustness sweep: {summary.samples} samples × {len(summary.controllers)} controller(s)",
        "",
        "| parameter | low | high | unit |",
        "|---|---|---|---|",
        *[f"| {n} | {low:.4g} | {high:.4g} | {unit} |" for n, (_, low, high, unit) in box.items()],
        "",
        "| controller | samples | balanced | median late max\\|θb\\| [rad] | worst late max\\|θb\\| [rad] "
        "| Assumption 1 held | median max\\|u\\| [N·m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for c, m in summary.controllers.items():
        lines.append(
            f"| {c} | {m['samples']} | {m['balanced']:.0%} | {m['median_late_max_abs_theta_b']:.3g} | "
            f"{m['worst_late_max_abs_theta_b']:.3g} | {m['assumption1_held']:.0%} | {m['median_max_abs_u']:.4g} |"
        )
    lines += ["", f"Failed samples: {summary.failed} (a fall is a result; an FMU error shows in `error`)."]
    lines += ["", "![success region](success_region.png)", "", "![precision](precision_histogram.png)", ""]
    return "\n".join(lines)


def write_sweep_report(summary: SweepSummary, frame: pd.DataFrame, out: str | Path) -> Path:
    """``report.md`` with ``success_region.png`` and ``precision_histogram.png`` beside it.

    Parameters
    ----------
    summary : SweepSummary
        From :func:`~mwip_cosim.studies.sweep.summarize`.
    frame : pandas.DataFrame
        The results table (the figures plot its samples).
    out : str or pathlib.Path
        Output directory.

    Returns
    -------
    pathlib.Path
        The report.
    """
    out = Path(out)
    _plot_success_region(summary, frame, out / "success_region.png")
    _plot_precision_histogram(summary, frame, out / "precision_histogram.png")
    return atomic_write_text(out / "report.md", _markdown(summary))


def write_report(
    frame: pd.DataFrame, out: Path, box: Mapping[str, tuple[str, float, float, str]] = DEFAULT_BOX
) -> Path:
    """``OUT/report.md`` with the success region, the precision histograms, the controllers compared.

    :func:`~mwip_cosim.studies.sweep.summarize`, then :func:`write_sweep_report`.

    Parameters
    ----------
    frame : pandas.DataFrame
        The results table.
    out : pathlib.Path
        Output directory (the figures go beside the report).
    box : mapping, optional
        The uncertainty box.

    Returns
    -------
    pathlib.Path
        The report.
    """
    return write_sweep_report(summarize(frame, box), frame, out)
