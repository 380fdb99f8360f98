"""Figures of the closed loop (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

#: The four quantities of Figs. 2-5 of the paper: column suffix, label, unit.
PAPER_QUANTITIES = (
    ("theta_b", r"$\theta_b$", "rad"),
    ("omega_b", r"$\dot\theta_b$", "rad/s"),
    ("omega_w", r"$\dot\theta_w$", "rad/s"),
    ("u", r"$u$", "N·m"),
)


def _pyplot():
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
    plt = _pyplot()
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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_late_error(
    t: np.ndarray,
    theta_b: np.ndarray,
    t_ref: np.ndarray,
    theta_b_ref: np.ndarray,
    path: str | Path,
    t_from: float = 5.0,
    label: str = "co-simulation",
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
        Legend label of the co-simulation.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    m, mr = t >= t_from, t_ref >= t_from
    ax.plot(t[m], theta_b[m], lw=1.0, label=label)
    ax.plot(t_ref[mr], theta_b_ref[mr], "--", lw=1.0, label="continuous-time reference")
    ax.set_ylim(-0.015, 0.015)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\theta_b$ [rad]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(rf"Late precision: $\theta_b$ after {t_from:g} s (axis of Fig. 6 of the paper)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
