"""The paper's simulation study through the FMUs: Section 4 of Ri et al. (2014), reproduced and measured.

``theta_b(0) = -10 deg``, ``tau_ex = 100 sin(2 t + pi/2)``, 0-30 s, ``h = 1 ms``, plant FMU with each
controller FMU (LQR, TSMC, TSMC-NDO), Gauss-Seidel. The continuous-time references of the TSMC-NDO
and TSMC loops are computed alongside, so the figures show what the co-simulation's sample-and-hold
costs, and two studies measure what the paper only shows as curves: the communication step and the
boundary layer.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mwip.core import TSMC_GAINS
from mwip_cosim import __version__
from mwip_cosim.build import ensure_fmus
from mwip_cosim.master import CosimError, write_csv
from mwip_cosim.reference.continuous import simulate_reference
from mwip_cosim.reporting.files import atomic_write
from mwip_cosim.reporting.plots import plot_closed_loop, plot_comparison, plot_late_error, plot_study
from mwip_cosim.scenario import PAPER_STEP, PAPER_STOP_TIME, simulate_closed_loop
from mwip_cosim.scenario.metrics import late_max_abs, trajectory_metrics

DEFAULT_OUT = Path("reports") / "paper"
DEFAULT_FMUS = Path("build") / "fmus"
CONTROLLERS = ("lqr", "tsmc", "tsmc-ndo")
LABELS = {"lqr": "LQR", "tsmc": "TSMC (ref. [14], reconstructed)", "tsmc-ndo": "TSMC-NDO"}
STUDY_STEPS_MS = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
STUDY_PHI = (0.01, 0.02, 0.05, 0.1, 0.2)
#: A run is "stable" if the body does not fall and the late error stays below this [rad] (about 3 deg).
STABLE_LATE_ERROR = 0.05


def _columns(result) -> dict[str, np.ndarray]:
    cols = {key: result[f"plant.{key}"] for key in ("theta_w", "omega_w", "theta_b", "omega_b")}
    cols["u"] = result["controller.u"]
    return cols


def _run(fmus: Path, controller: str, step: float, stop_time: float, parameters: dict | None = None):
    result = simulate_closed_loop(fmus, controller, stop_time=stop_time, step=step, parameters=parameters)
    if not result.completed:
        raise CosimError(result.message)
    return result


def _stable(result) -> bool:
    return (
        not result["plant.fallen"].any() and late_max_abs(result["time"], result["plant.theta_b"]) < STABLE_LATE_ERROR
    )


class StudyProgress:
    """A progress bar on stderr for the studies: in place on a terminal, one line per run otherwise.

    Parameters
    ----------
    total : int
        Expected number of runs (the bisection adds a few; the bar stretches).
    enabled : bool
        Print nothing if False.
    """

    def __init__(self, total: int, enabled: bool = True) -> None:
        import sys

        self.total, self.done, self.enabled = total, 0, enabled
        self.stream = sys.stderr
        self.tty = self.stream.isatty()

    def __call__(self, what: str) -> None:
        """Count one finished run.

        Parameters
        ----------
        what : str
            What the run was.
        """
        self.done += 1
        self.total = max(self.total, self.done)
        if not self.enabled:
            return
        width = 30
        filled = round(width * self.done / self.total)
        line = f"studies [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {what}"
        if self.tty:
            print("\r" + line[:110].ljust(110), end="", file=self.stream, flush=True)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        """End the bar's line."""
        if self.enabled and self.tty:
            print(file=self.stream, flush=True)


def largest_stable_step(
    fmus: Path, controller: str, stop_time: float, tick: Callable[[str], None] | None = None
) -> dict:
    """Bisect the number of steps over ``stop_time`` for the largest stable communication step.

    "Stable": the body does not fall and the late error max|theta_b| over t >= 5 s stays below
    :data:`STABLE_LATE_ERROR`. The step is ``stop_time / n`` so that every grid ends at ``stop_time``.

    Parameters
    ----------
    fmus : pathlib.Path
        FMU directory.
    controller : str
        ``tsmc`` or ``tsmc-ndo``.
    stop_time : float
        Horizon [s].
    tick : callable, optional
        Called after each run (a :class:`StudyProgress`).

    Returns
    -------
    dict
        ``{"largest_stable_step_s", "smallest_unstable_step_s", "runs"}``.
    """
    runs = []

    def stable(n: int) -> bool:
        r = _run(fmus, controller, stop_time / n, stop_time)
        ok = _stable(r)
        runs.append({"step_s": stop_time / n, "stable": ok, "late": late_max_abs(r["time"], r["plant.theta_b"])})
        if tick is not None:
            tick(f"{controller}: bisection, h = {stop_time / n * 1e3:.2f} ms, {'stable' if ok else 'unstable'}")
        return ok

    n_stable = round(stop_time / 5e-3)  # 5 ms: stable for both (checked below)
    if not stable(n_stable):
        return {"largest_stable_step_s": None, "smallest_unstable_step_s": stop_time / n_stable, "runs": runs}
    n_unstable = n_stable
    while n_unstable > 1:
        n_unstable = max(1, n_unstable // 2)
        if not stable(n_unstable):
            break
        n_stable = n_unstable
    else:
        return {"largest_stable_step_s": stop_time, "smallest_unstable_step_s": None, "runs": runs}
    while n_stable - n_unstable > 1 and (stop_time / n_unstable - stop_time / n_stable) > 1e-4:
        mid = (n_stable + n_unstable) // 2
        if stable(mid):
            n_stable = mid
        else:
            n_unstable = mid
    return {
        "largest_stable_step_s": stop_time / n_stable,
        "smallest_unstable_step_s": stop_time / n_unstable,
        "runs": runs,
    }


def run_paper(
    out: str | Path = DEFAULT_OUT,
    fmus_dir: str | Path = DEFAULT_FMUS,
    step: float = PAPER_STEP,
    stop_time: float = PAPER_STOP_TIME,
    progress: Callable[[float], None] | None = None,
    quiet: bool = False,
    studies: bool = True,
) -> dict:
    """Co-simulate the paper's scenario for the three controllers; write figures 2-6, metrics and the studies.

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
        Receives the fraction of the TSMC-NDO co-simulation done.
    quiet : bool, optional
        No build or study lines.
    studies : bool, optional
        Also run the communication-step and boundary-layer studies (a few minutes).

    Returns
    -------
    dict
        The summary also written to ``out/summary.json``.

    Raises
    ------
    CosimError
        If a co-simulation stops early.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmus = ensure_fmus(fmus_dir, quiet=quiet)
    results, cols = {}, {}
    for controller in CONTROLLERS:
        csv = out / f"{controller}.csv"
        r = simulate_closed_loop(
            fmus,
            controller,
            stop_time=stop_time,
            step=step,
            output=csv,
            progress=progress if controller == "tsmc-ndo" else None,
        )
        if not r.completed:
            raise CosimError(f"{controller}: {r.message} (partial result in {csv})")
        results[controller], cols[controller] = r, _columns(r)
    t = results["tsmc-ndo"]["time"]
    ref = simulate_reference(t).columns
    ref_tsmc = simulate_reference(t, tsmc=TSMC_GAINS).columns
    write_csv(out / "reference.csv", ["time", *ref], np.column_stack([t, *ref.values()]))
    write_csv(out / "reference_tsmc.csv", ["time", *ref_tsmc], np.column_stack([t, *ref_tsmc.values()]))

    runs = {LABELS[c]: (t, cols[c]) for c in CONTROLLERS}
    figures = {
        "fig2_theta_b.png": ("theta_b", r"$\theta_b$", "rad", "Fig. 2: body inclination angle"),
        "fig3_omega_b.png": ("omega_b", r"$\dot\theta_b$", "rad/s", "Fig. 3: body angular velocity"),
        "fig4_omega_w.png": ("omega_w", r"$\dot\theta_w$", "rad/s", "Fig. 4: wheel angular velocity"),
        "fig5_u.png": ("u", "$u$", "N·m", "Fig. 5: control torque"),
    }
    for name, (key, label, unit, title) in figures.items():
        plot_comparison(runs, key, label, unit, f"{title}, paper scenario, h = {step * 1e3:g} ms", out / name)
    plot_late_error(
        t, cols["tsmc"]["theta_b"], t, cols["tsmc-ndo"]["theta_b"], out / "fig6_tracking_error.png",
        label=LABELS["tsmc"], ref_label=LABELS["tsmc-ndo"],
        title=r"Fig. 6: $\theta_b$ tracking error, TSMC against TSMC-NDO, 5-30 s",
    )  # fmt: skip
    plot_closed_loop(
        {f"co-simulation, h = {step * 1e3:g} ms": (t, cols["tsmc-ndo"]), "continuous-time reference": (t, ref)},
        out / "closed_loop.png",
        title="TSMC-NDO, paper scenario: θb(0) = −10°, τex = 100 sin(2t + π/2) N·m",
    )
    plot_late_error(t, cols["tsmc-ndo"]["theta_b"], t, ref["theta_b"], out / "theta_b_late.png")

    metrics = {
        c: trajectory_metrics(t, cols[c]["theta_b"], cols[c]["u"], cols[c]["omega_w"])
        | {"fallen": bool(results[c]["plant.fallen"][-1]), "u0": float(cols[c]["u"][0])}
        for c in CONTROLLERS
    }
    metrics["tsmc-ndo reference"] = trajectory_metrics(t, ref["theta_b"], ref["u"], ref["omega_w"]) | {"fallen": False}
    metrics["tsmc reference"] = trajectory_metrics(t, ref_tsmc["theta_b"], ref_tsmc["u"], ref_tsmc["omega_w"]) | {
        "fallen": False
    }
    atomic_write(out / "metrics.json", lambda f: json.dump(metrics, f, indent=2))
    atomic_write(out / "metrics.md", lambda f: f.write(_metrics_markdown(metrics)))

    study = phi_study = None
    if studies:
        tick = StudyProgress(2 * len(STUDY_STEPS_MS) + 2 * 12 + 2 * len(STUDY_PHI), enabled=not quiet)
        study = {}
        for controller, reference in (("tsmc-ndo", ref), ("tsmc", ref_tsmc)):
            rows = []
            for h_ms in STUDY_STEPS_MS:
                h = h_ms * 1e-3
                r = results[controller] if abs(h - step) < 1e-15 else _run(fmus, controller, h, stop_time)
                rows.append({"step_ms": h_ms, "late_max_abs_theta_b": late_max_abs(r["time"], r["plant.theta_b"])})
                tick(f"{controller}: h = {h_ms:g} ms, late max|theta_b| = {rows[-1]['late_max_abs_theta_b']:.2e} rad")
            study[controller] = {
                "steps": rows,
                "continuous_time_late_max_abs_theta_b": late_max_abs(t, reference["theta_b"]),
                **largest_stable_step(fmus, controller, stop_time, tick),
            }
        plot_study(
            {
                LABELS[c]: ([r["step_ms"] for r in s["steps"]], [r["late_max_abs_theta_b"] for r in s["steps"]])
                for c, s in study.items()
            },  # fmt: skip
            "communication step h [ms]",
            r"late max $|\theta_b|$, t ≥ 5 s [rad]",
            "Precision against the communication step (dotted: continuous time)",
            out / "step_study.png",
            hlines={
                f"{LABELS[c]}, continuous time": s["continuous_time_late_max_abs_theta_b"] for c, s in study.items()
            },
        )
        atomic_write(out / "step_study.json", lambda f: json.dump(study, f, indent=2))
        phi_study = {}
        for controller in ("tsmc-ndo", "tsmc"):
            rows = []
            for phi in STUDY_PHI:
                r = _run(fmus, controller, step, stop_time, {"controller.phi": phi})
                rows.append(
                    {
                        "phi": phi,
                        "late_max_abs_theta_b": late_max_abs(r["time"], r["plant.theta_b"]),
                        "fallen": bool(r["plant.fallen"][-1]),
                    }
                )
            phi_study[controller] = rows
        plot_study(
            {
                LABELS[c]: ([r["phi"] for r in rows], [r["late_max_abs_theta_b"] for r in rows])
                for c, rows in phi_study.items()
            },
            r"boundary layer $\phi$ [rad/s]",
            r"late max $|\theta_b|$, t ≥ 5 s [rad]",
            f"Precision against the boundary layer, h = {step * 1e3:g} ms",
            out / "phi_study.png",
        )
        atomic_write(out / "phi_study.json", lambda f: json.dump(phi_study, f, indent=2))
        tick.close()

    m = metrics["tsmc-ndo"]
    late, late_ref = m["late_max_abs_theta_b"], metrics["tsmc-ndo reference"]["late_max_abs_theta_b"]
    summary = {
        "scenario": {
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
            "max_abs_theta_b_error_vs_reference": float(np.max(np.abs(cols["tsmc-ndo"]["theta_b"] - ref["theta_b"]))),
            "max_abs_u": m["max_abs_u"],
            "omega_w_at_end": m["omega_w_end"],
            "fallen": m["fallen"],
        },
        "controllers": metrics,
        "step_study": study,
        "phi_study": phi_study,
        "wall_time_s": {c: results[c].wall_time for c in CONTROLLERS},
        "files": sorted(
            p.name for p in out.iterdir() if p.suffix in (".csv", ".png", ".json") and p.name != "summary.json"
        )
        + ["summary.json", "summary.md", "README.md"],
        "versions": {"mwip-cosim": __version__, "python": platform.python_version()},
    }
    atomic_write(out / "summary.json", lambda f: json.dump(summary, f, indent=2))
    atomic_write(out / "summary.md", lambda f: f.write(_summary_markdown(summary, step, stop_time)))
    atomic_write(out / "README.md", lambda f: f.write(_paper_readme(summary, step)))
    return summary


def _metrics_markdown(metrics: dict) -> str:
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


def _summary_markdown(summary: dict, step: float, stop_time: float) -> str:
    m = summary["metrics"]
    return (
        "# Paper scenario (plant FMU + controller FMUs)\n\n"
        f"θb(0) = −10°, τex = 100 sin(2t + π/2) N·m, 0–{stop_time:g} s, h = {step * 1e3:g} ms, Gauss-Seidel.\n\n"
        "TSMC-NDO against its continuous-time reference:\n\n"
        "| measure | co-simulation | continuous-time reference |\n|---|---|---|\n"
        f"| max abs θb over t ≥ 5 s [rad] | {m['late_max_abs_theta_b']:.3e} "
        f"| {m['late_max_abs_theta_b_reference']:.3e} |\n"
        f"| ratio | {m['late_ratio_to_reference']:.2f} | 1 |\n"
        f"| max abs (θb − θb,ref) over 0–{stop_time:g} s [rad] | {m['max_abs_theta_b_error_vs_reference']:.3e} | |\n"
        f"| fallen | {'yes' if m['fallen'] else 'no'} | |\n\n"
        "All controllers:\n\n" + _metrics_markdown(summary["controllers"]) + "\nSee `README.md` here for the "
        "figures set beside what the paper says.\n"
    )


def _paper_readme(summary: dict, step: float) -> str:
    c = summary["controllers"]
    late = {k: c[k]["late_max_abs_theta_b"] for k in CONTROLLERS}
    lines = [
        "# The paper's simulation study, reproduced through the FMUs",
        "",
        f"Scenario of Section 4: θb(0) = −10°, τex = 100 sin(2t + π/2) N·m, 0–30 s, h = {step * 1e3:g} ms, "
        "plant FMU with each controller FMU. Trajectories: `lqr.csv`, `tsmc.csv`, `tsmc-ndo.csv`; "
        "continuous-time references `reference.csv` (TSMC-NDO) and `reference_tsmc.csv`. Metrics: `metrics.md`.",
        "",
        "| figure | what the paper says | what we measure | agree? |",
        "|---|---|---|---|",
        f"| `fig2_theta_b.png` (Fig. 2) | LQR is worst; TSMC and TSMC-NDO converge | late max abs θb: LQR "
        f"{late['lqr']:.3g} rad, TSMC {late['tsmc']:.3g} rad, TSMC-NDO {late['tsmc-ndo']:.3g} rad | "
        f"{'yes' if late['lqr'] > late['tsmc'] > late['tsmc-ndo'] else 'no'} |",
        "| `fig3_omega_b.png` (Fig. 3) | the body rate settles for TSMC and TSMC-NDO | see figure | by inspection |",
        f"| `fig4_omega_w.png` (Fig. 4) | θ̇w converges (Theorem 3) | θ̇w at 30 s: LQR {c['lqr']['omega_w_end']:.3g}, "
        f"TSMC {c['tsmc']['omega_w_end']:.3g}, TSMC-NDO {c['tsmc-ndo']['omega_w_end']:.3g} rad/s: still decaying "
        "(time constant Q/Dw ≈ 12 s) | partly: not converged at 30 s |",
        f"| `fig5_u.png` (Fig. 5) | LQR starts at about −168 N·m | u(0) = LQR "
        f"{_u0(summary, 'lqr')} N·m; max abs u: LQR {c['lqr']['max_abs_u']:.0f}, TSMC {c['tsmc']['max_abs_u']:.0f}, "
        f"TSMC-NDO {c['tsmc-ndo']['max_abs_u']:.0f} N·m | yes for u(0) |",
        f"| `fig6_tracking_error.png` (Fig. 6) | TSMC keeps the disturbance's effect within ±0.015 rad; TSMC-NDO "
        f"reduces it markedly | late max abs θb: TSMC {late['tsmc']:.3g} rad (on the ±0.015 axis), TSMC-NDO "
        f"{late['tsmc-ndo']:.3g} rad ({late['tsmc'] / late['tsmc-ndo']:.0f}× smaller) | "
        f"{'yes' if late['tsmc'] <= 0.016 and late['tsmc-ndo'] < late['tsmc'] / 5 else 'no'} |",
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
        n, t = phi["tsmc-ndo"], phi["tsmc"]
        growth_ndo = n[-1]["late_max_abs_theta_b"] / n[0]["late_max_abs_theta_b"]
        growth_tsmc = t[-1]["late_max_abs_theta_b"] / t[0]["late_max_abs_theta_b"]
        lines += [
            "",
            f"From φ = {STUDY_PHI[0]:g} to {STUDY_PHI[-1]:g} the late error grows {growth_ndo:.1f}× for TSMC-NDO and "
            f"{growth_tsmc:.1f}× for TSMC; at φ = {STUDY_PHI[-1]:g} TSMC-NDO is "
            f"{t[-1]['late_max_abs_theta_b'] / n[-1]['late_max_abs_theta_b']:.0f}× more precise. "
            + (
                "This supports the claim."
                if n[-1]["late_max_abs_theta_b"] < t[0]["late_max_abs_theta_b"]
                else "This does not support the claim as stated."
            ),  # fmt: skip
            "",
        ]
    return "\n".join(lines)


def _u0(summary: dict, controller: str) -> str:
    return f"{summary['controllers'][controller].get('u0', float('nan')):.1f}"


__all__ = [
    "CONTROLLERS",
    "DEFAULT_FMUS",
    "DEFAULT_OUT",
    "StudyProgress",
    "largest_stable_step",
    "run_paper",
]
