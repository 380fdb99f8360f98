"""The paper's scenario through the FMUs: Section 4 of Ri et al. (2014).

``theta_b(0) = -10 deg``, ``tau_ex = 100 sin(2 t + pi/2)``, 0-30 s, ``h = 1 ms``,
plant FMU + TSMC-NDO controller FMU, Gauss-Seidel. The continuous-time
reference of the same loop is computed alongside, so every figure shows what
the co-simulation's sample-and-hold costs.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import __version__
from .build import build_fmus, fmus_current
from .master import CosimError, write_csv
from .metrics import late_max_abs
from .plots import plot_closed_loop, plot_late_error
from .reference import simulate_reference
from .scenario import PAPER_STEP, PAPER_STOP_TIME, simulate_closed_loop

DEFAULT_OUT = Path("reports") / "paper"
DEFAULT_FMUS = Path("build") / "fmus"


def ensure_fmus(fmus_dir: str | Path = DEFAULT_FMUS, quiet: bool = False) -> Path:
    """Build the FMUs into ``fmus_dir`` unless they are there and current.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path, optional
        Directory of the FMUs.
    quiet : bool, optional
        Do not print the build lines.

    Returns
    -------
    pathlib.Path
        ``fmus_dir``.
    """
    fmus_dir = Path(fmus_dir)
    if not fmus_current(fmus_dir):
        build_fmus(fmus_dir, quiet=quiet)
    return fmus_dir


def run_paper(
    out: str | Path = DEFAULT_OUT,
    fmus_dir: str | Path = DEFAULT_FMUS,
    step: float = PAPER_STEP,
    stop_time: float = PAPER_STOP_TIME,
    progress: Callable[[float], None] | None = None,
    quiet: bool = False,
) -> dict:
    """Co-simulate the paper's closed loop and write its trajectory, figures and summary.

    Parameters
    ----------
    out : str or pathlib.Path, optional
        Output directory (default ``reports/paper``).
    fmus_dir : str or pathlib.Path, optional
        FMU directory; the FMUs are built there if missing or stale.
    step : float, optional
        Communication step [s].
    stop_time : float, optional
        End time [s].
    progress : callable, optional
        Receives the fraction of the co-simulation done.
    quiet : bool, optional
        Do not print build lines.

    Returns
    -------
    dict
        The summary also written to ``out/summary.json``.

    Raises
    ------
    CosimError
        If the co-simulation stops early (the partial CSV is kept).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmus_dir = ensure_fmus(fmus_dir, quiet=quiet)
    csv = out / "tsmc-ndo.csv"
    result = simulate_closed_loop(fmus_dir, "tsmc-ndo", stop_time=stop_time, step=step, progress=progress, output=csv)
    if not result.completed:
        raise CosimError(f"{result.message} (partial result in {csv})")
    t = result["time"]
    reference = simulate_reference(t)
    ref_cols = reference.columns
    write_csv(out / "reference.csv", ["time", *ref_cols], np.column_stack([t, *ref_cols.values()]))
    cosim_cols = {key: result[f"plant.{key}"] for key in ("theta_w", "omega_w", "theta_b", "omega_b")}
    cosim_cols["u"] = result["controller.u"]
    plot_closed_loop(
        {f"co-simulation, h = {step * 1e3:g} ms": (t, cosim_cols), "continuous-time reference": (t, ref_cols)},
        out / "closed_loop.png",
        title="TSMC-NDO, paper scenario: θb(0) = −10°, τex = 100 sin(2t + π/2) N·m",
    )
    plot_late_error(t, cosim_cols["theta_b"], t, ref_cols["theta_b"], out / "theta_b_late.png")
    late, late_ref = late_max_abs(t, cosim_cols["theta_b"]), late_max_abs(t, ref_cols["theta_b"])
    summary = {
        "scenario": {
            "controller": "tsmc-ndo",
            "theta_b0_deg": -10.0,
            "tau_ex": "100 sin(2 t + pi/2) N.m",
            "stop_time": stop_time,
            "step": step,
            "algorithm": "gauss-seidel",
        },
        "metrics": {
            "late_max_abs_theta_b": late,
            "late_max_abs_theta_b_reference": late_ref,
            "late_ratio_to_reference": late / late_ref,
            "max_abs_theta_b_error_vs_reference": float(np.max(np.abs(cosim_cols["theta_b"] - ref_cols["theta_b"]))),
            "max_abs_u": float(np.max(np.abs(cosim_cols["u"]))),
            "omega_w_at_end": float(cosim_cols["omega_w"][-1]),
            "fallen": bool(result["plant.fallen"][-1]),
        },
        "wall_time_s": result.wall_time,
        "files": sorted(p.name for p in out.iterdir() if p.suffix in (".csv", ".png")) + ["summary.json", "summary.md"],
        "versions": {"mwip-cosim": __version__, "python": platform.python_version()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    m = summary["metrics"]
    (out / "summary.md").write_text(
        "# Paper scenario, TSMC-NDO (plant FMU + controller FMU)\n\n"
        f"θb(0) = −10°, τex = 100 sin(2t + π/2) N·m, 0–{stop_time:g} s, h = {step * 1e3:g} ms, Gauss-Seidel.\n\n"
        "| measure | co-simulation | continuous-time reference |\n|---|---|---|\n"
        f"| max abs θb over t ≥ 5 s [rad] | {m['late_max_abs_theta_b']:.3e} "
        f"| {m['late_max_abs_theta_b_reference']:.3e} |\n"
        f"| ratio | {m['late_ratio_to_reference']:.2f} | 1 |\n"
        f"| max abs (θb − θb,ref) over 0–{stop_time:g} s [rad] | {m['max_abs_theta_b_error_vs_reference']:.3e} | |\n"
        f"| max abs u [N·m] | {m['max_abs_u']:.1f} | {float(np.max(np.abs(ref_cols['u']))):.1f} |\n"
        f"| θ̇w at {stop_time:g} s [rad/s] | {m['omega_w_at_end']:.4f} | {float(ref_cols['omega_w'][-1]):.4f} |\n"
        f"| fallen | {'yes' if m['fallen'] else 'no'} | |\n\n"
        "Figures: `closed_loop.png` (θb, θ̇b, θ̇w, u), `theta_b_late.png` (θb after 5 s on the ±0.015 rad axis "
        "of Fig. 6). Trajectories: `tsmc-ndo.csv`, `reference.csv`.\n"
    )
    return summary
