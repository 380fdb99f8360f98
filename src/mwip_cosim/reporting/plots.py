"""Figures of the closed loop (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import ModuleType

import numpy as np

from mwip_cosim.files import atomic_savefig

#: The four quantities of Figs. 2-5 of the paper: column suffix, label, unit.
PAPER_QUANTITIES = (
    ("theta_b", r"$\theta_b$", "rad"),
    ("omega_b", r"$\dot\theta_b$", "rad/s"),
    ("omega_w", r"$\dot\theta_w$", "rad/s"),
    ("u", r"$u$", "N·m"),
)


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend: figures are written to files, never shown.

    Returns
    -------
    module
        ``matplotlib.pyplot``, imported here so that a run that draws nothing does not load it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_closed_loop(
    curves: Mapping[str, tuple[np.ndarray, Mapping[str, np.ndarray]]],
    path: str | Path,
    title: str = "",
) -> Path:
    """Plot theta_b, omega_b, omega_w and u of one or more runs, one panel each.

    Parameters
    ----------
    curves : mapping of str to (t, columns)
        Label to ``(time, {"theta_b": ..., "omega_b": ..., "omega_w": ..., "u": ...})``.
    path : str or pathlib.Path
        PNG file to write.
    title : str, optional
        Figure title.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, constrained_layout=True)
    styles = ["-", "--", ":", "-."]
    for (label, (t, columns)), style in zip(curves.items(), styles * 4):
        for ax, (key, name, unit) in zip(axes.flat, PAPER_QUANTITIES):
            ax.plot(t, columns[key], style, lw=1.2, label=label)
            ax.set_ylabel(f"{name} [{unit}]")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    return atomic_savefig(fig, path, 120)


def plot_late_error(
    t: np.ndarray,
    theta_b: np.ndarray,
    t_ref: np.ndarray,
    theta_b_ref: np.ndarray,
    path: str | Path,
    t_from: float = 5.0,
    label: str = "co-simulation",
    ref_label: str = "continuous-time reference",
    title: str | None = None,
) -> Path:
    """Plot theta_b after ``t_from`` against the continuous-time reference, on the paper's +-0.015 rad axis.

    Parameters
    ----------
    t, theta_b : numpy.ndarray
        Co-simulated time [s] and body angle [rad].
    t_ref, theta_b_ref : numpy.ndarray
        Reference time and body angle.
    path : str or pathlib.Path
        PNG file to write.
    t_from : float, optional
        Start of the window [s] (5 s, as Fig. 6 of the paper).
    label : str, optional
        Legend label of the first curve.
    ref_label : str, optional
        Legend label of the second curve.
    title : str, optional
        Figure title.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    m, mr = t >= t_from, t_ref >= t_from
    ax.plot(t[m], theta_b[m], lw=1.0, label=label)
    ax.plot(t_ref[mr], theta_b_ref[mr], "--", lw=1.0, label=ref_label)
    ax.set_ylim(-0.015, 0.015)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\theta_b$ [rad]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or rf"Late precision: $\theta_b$ after {t_from:g} s (axis of Fig. 6 of the paper)")
    return atomic_savefig(fig, path, 120)


def plot_comparison(
    runs: Mapping[str, tuple[np.ndarray, Mapping[str, np.ndarray]]],
    key: str,
    label: str,
    unit: str,
    title: str,
    path: str | Path,
) -> Path:
    """One quantity of several runs on one axis (Figs. 2-5 of the paper).

    Parameters
    ----------
    runs : mapping of str to (t, columns)
        Controller name to its trajectory.
    key : str
        Column to plot.
    label, unit : str
        Axis label and unit.
    title : str
        Figure title.
    path : str or pathlib.Path
        PNG file.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9, 4), constrained_layout=True)
    for (name, (t, columns)), style in zip(runs.items(), ["-", "--", "-", ":"]):
        ax.plot(t, columns[key], style, lw=1.1, label=name)
    ax.set(xlabel="time [s]", ylabel=f"{label} [{unit}]", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return atomic_savefig(fig, path, 110)


def plot_study(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    xlabel: str,
    ylabel: str,
    title: str,
    path: str | Path,
    hlines: Mapping[str, float] | None = None,
) -> Path:
    """Log-log curves of a parameter study (communication step, boundary layer).

    Parameters
    ----------
    curves : mapping of str to (x, y)
        Label to data.
    xlabel, ylabel, title : str
        Texts.
    path : str or pathlib.Path
        PNG file.
    hlines : mapping of str to float, optional
        Horizontal reference lines by label.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5), constrained_layout=True)
    for label, (x, y) in curves.items():
        ax.loglog(x, y, "o-", label=label)
    for label, y in (hlines or {}).items():
        ax.axhline(y, ls=":", lw=0.9, color="k")
        ax.annotate(label, (ax.get_xlim()[0], y), fontsize=7, va="bottom")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return atomic_savefig(fig, path, 110)


def plot_crosscheck(runs: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str | Path) -> Path:
    """theta_b in every master, and each master's distance from the first (our Gauss-Seidel run).

    Parameters
    ----------
    runs : mapping of str to (t, theta_b)
        Master name to its trajectory, on the same time points; the first is the reference.
    path : str or pathlib.Path
        PNG file.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    plt = pyplot()
    fig, (ax, ax_d) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    (_, ref), *_ = runs.values()
    for i, ((name, (t, theta_b)), style) in enumerate(zip(runs.items(), ["-", "--", "-.", ":"])):
        ax.plot(t, theta_b, style, color=f"C{i}", lw=1.1, label=name)
        if i:
            ax_d.semilogy(t, np.maximum(np.abs(theta_b - ref), 1e-16), style, color=f"C{i}", lw=0.9, label=name)
    ax.set(ylabel="theta_b [rad]", title="Closed loop in each master")
    ax_d.set(xlabel="time [s]", ylabel="|theta_b - ours (Gauss-Seidel)| [rad]")
    for a in (ax, ax_d):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    return atomic_savefig(fig, path, 110)
