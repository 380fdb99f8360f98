"""The paper's simulation study through the FMUs: Section 4 of Ri et al. (2014), reproduced and measured.

``theta_b(0) = -10 deg``, ``tau_ex = 100 sin(2 t + pi/2)``, 0-30 s, ``h = 1 ms``, plant FMU with each
controller FMU (LQR, TSMC, TSMC-NDO), Gauss-Seidel. The continuous-time references of the TSMC-NDO
and TSMC loops are computed alongside, so the figures show what the co-simulation's sample-and-hold
costs, and two studies measure what the paper only shows as curves: the communication step and the
boundary layer.
"""

from __future__ import annotations

import platform
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mwip.core import TSMC_GAINS
from mwip_cosim import __version__
from mwip_cosim.master import CosimError, CosimResult
from mwip_cosim.reference.continuous import simulate_reference
from mwip_cosim.scenario import PAPER, PAPER_STEP, PAPER_STOP_TIME, STATES, simulate_closed_loop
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
    cols = {key: result[f"plant.{key}"] for key in STATES}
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
        Receives one line per finished run (:class:`~mwip_cosim.reporting.progress.Progress`).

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


#: Runs the two studies make, for the progress bar (the bisections' 12 each are a guess; the bar stretches).
STUDY_RUNS = 2 * len(STUDY_STEPS_MS) + 2 * 12 + 2 * len(STUDY_PHI)


class PaperRunError(CosimError):
    """A co-simulation of the paper's scenario stopped early; it carries the runs so far for the record.

    Parameters
    ----------
    controller : str
        The controller whose run stopped.
    result : CosimResult
        Its partial trajectory.
    finished : dict of str to CosimResult
        The controllers' runs that completed before it.
    """

    def __init__(self, controller: str, result: CosimResult, finished: dict[str, CosimResult]) -> None:
        super().__init__(f"{controller}: {result.message}")
        self.controller, self.result, self.finished = controller, result, finished


@dataclass
class PaperResult:
    """The paper's scenario through the FMUs, with its references and studies: what ``mwip-cosim paper`` reports.

    Attributes
    ----------
    step : float
        Communication step [s].
    stop_time : float
        End time [s].
    runs : dict of str to CosimResult
        The co-simulation of each of :data:`CONTROLLERS`.
    reference : dict of str to numpy.ndarray
        The continuous-time TSMC-NDO loop on the co-simulation's time points (``theta_w`` ... ``u``).
    reference_tsmc : dict of str to numpy.ndarray
        The same for the TSMC loop.
    metrics : dict of str to dict
        :func:`~.scenario.metrics.trajectory_metrics` of each controller (with ``fallen`` and ``u0``) and of
        the two references (``"tsmc-ndo reference"``, ``"tsmc reference"``).
    step_study : dict or None
        Per controller (``tsmc-ndo``, ``tsmc``): the late error at each of :data:`STUDY_STEPS_MS`, the
        continuous-time one, and :func:`largest_stable_step`; None if not run.
    phi_study : dict or None
        Per controller: the late error and the fall at each of :data:`STUDY_PHI`; None if not run.
    """

    step: float
    stop_time: float
    runs: dict[str, CosimResult]
    reference: dict[str, np.ndarray]
    reference_tsmc: dict[str, np.ndarray]
    metrics: dict[str, dict]
    step_study: dict | None = None
    phi_study: dict | None = None

    @property
    def time(self) -> np.ndarray:
        """The communication points [s] (shared by every run and both references)."""
        return self.runs["tsmc-ndo"]["time"]

    def columns(self, controller: str) -> dict[str, np.ndarray]:
        """The four states and ``u`` of one controller's run, by their plain names.

        Parameters
        ----------
        controller : str
            One of :data:`CONTROLLERS`.

        Returns
        -------
        dict of str to numpy.ndarray
            ``theta_w``, ``omega_w``, ``theta_b``, ``omega_b``, ``u``.
        """
        return _columns(self.runs[controller])

    def findings(self) -> dict:
        """The comparisons the report states: orderings, ratios and the verdicts set beside the paper.

        Returns
        -------
        dict
            ``late_max_abs_theta_b`` per controller, ``fig2_agrees`` (LQR worst, then TSMC, then TSMC-NDO),
            ``tsmc_over_tsmc_ndo``, ``fig6_agrees``, and with the boundary-layer study
            ``phi_growth`` per controller, ``phi_tsmc_over_tsmc_ndo_at_largest`` and ``phi_supports_claim``.
        """
        late = {k: self.metrics[k]["late_max_abs_theta_b"] for k in CONTROLLERS}
        found = {
            "late_max_abs_theta_b": late,
            "fig2_agrees": late["lqr"] > late["tsmc"] > late["tsmc-ndo"],
            "tsmc_over_tsmc_ndo": late["tsmc"] / late["tsmc-ndo"],
            # Fig. 6: TSMC on the paper's +-0.015 rad axis (to 0.016 rad), TSMC-NDO at least 5x smaller.
            "fig6_agrees": late["tsmc"] <= 0.016 and late["tsmc-ndo"] < late["tsmc"] / 5,
        }
        if self.phi_study:
            n, t = self.phi_study["tsmc-ndo"], self.phi_study["tsmc"]
            found["phi_growth"] = {
                k: rows[-1]["late_max_abs_theta_b"] / rows[0]["late_max_abs_theta_b"]
                for k, rows in self.phi_study.items()
            }
            found["phi_tsmc_over_tsmc_ndo_at_largest"] = t[-1]["late_max_abs_theta_b"] / n[-1]["late_max_abs_theta_b"]
            # The claim: TSMC-NDO at the largest phi still beats TSMC at the smallest.
            found["phi_supports_claim"] = n[-1]["late_max_abs_theta_b"] < t[0]["late_max_abs_theta_b"]
        return found

    def summary(self, files: list[str] | None = None) -> dict:
        """The JSON summary (``summary.json``): scenario, TSMC-NDO against its reference, every controller, studies.

        Parameters
        ----------
        files : list of str, optional
            The files of the report, listed under ``files`` if given.

        Returns
        -------
        dict
            ``scenario``, ``metrics``, ``controllers``, ``step_study``, ``phi_study``, ``wall_time_s``,
            ``files``, ``versions``, ``findings``.
        """
        m = self.metrics["tsmc-ndo"]
        late, late_ref = m["late_max_abs_theta_b"], self.metrics["tsmc-ndo reference"]["late_max_abs_theta_b"]
        theta_b = self.runs["tsmc-ndo"]["plant.theta_b"]
        summary = {
            "scenario": {
                "theta_b0_deg": PAPER.theta_b0_deg,
                "tau_ex": PAPER.disturbance_text(),
                "stop_time": self.stop_time,
                "step": self.step,
                "algorithm": "gauss-seidel",
            },
            "metrics": {
                "late_max_abs_theta_b": late,
                "late_max_abs_theta_b_reference": late_ref,
                "late_ratio_to_reference": late / late_ref,
                "max_abs_theta_b_error_vs_reference": float(np.max(np.abs(theta_b - self.reference["theta_b"]))),
                "max_abs_u": m["max_abs_u"],
                "omega_w_at_end": m["omega_w_end"],
                "fallen": m["fallen"],
            },
            "controllers": self.metrics,
            "step_study": self.step_study,
            "phi_study": self.phi_study,
            "wall_time_s": {c: self.runs[c].wall_time for c in CONTROLLERS},
        }
        if files is not None:
            summary["files"] = files
        summary["versions"] = {"mwip-cosim": __version__, "python": platform.python_version()}
        summary["findings"] = self.findings()
        return summary

    def to_json(self) -> dict:
        """The summary without the file list (see :meth:`summary`).

        Returns
        -------
        dict
            Plain data.
        """
        return self.summary()


def _metrics(t: np.ndarray, columns: dict[str, np.ndarray]) -> dict:
    return trajectory_metrics(t, columns["theta_b"], columns["u"], columns["omega_w"])


def step_study(
    fmus: Path,
    runs: dict[str, CosimResult],
    references: dict[str, dict[str, np.ndarray]],
    step: float,
    stop_time: float,
    tick: Callable[[str], None] | None = None,
) -> dict:
    """The late error against the communication step, and the largest stable step, for TSMC-NDO and TSMC.

    Parameters
    ----------
    fmus : pathlib.Path
        FMU directory.
    runs : dict of str to CosimResult
        The runs at ``step`` (reused where a study step equals it).
    references : dict of str to dict
        The continuous-time loop of each controller (``theta_b`` at least).
    step : float
        The scenario's communication step [s].
    stop_time : float
        Horizon [s].
    tick : callable, optional
        Receives one line per finished run.

    Returns
    -------
    dict
        Per controller: ``steps`` (``step_ms``, ``late_max_abs_theta_b``),
        ``continuous_time_late_max_abs_theta_b`` and the keys of :func:`largest_stable_step`.
    """
    tick = tick or (lambda line: None)
    study = {}
    for controller, reference in references.items():
        t = runs[controller]["time"]
        rows = []
        for h_ms in STUDY_STEPS_MS:
            h = h_ms * 1e-3
            r = runs[controller] if abs(h - step) < 1e-15 else _run(fmus, controller, h, stop_time)
            rows.append({"step_ms": h_ms, "late_max_abs_theta_b": late_max_abs(r["time"], r["plant.theta_b"])})
            tick(f"{controller}: h = {h_ms:g} ms, late max|theta_b| = {rows[-1]['late_max_abs_theta_b']:.2e} rad")
        study[controller] = {
            "steps": rows,
            "continuous_time_late_max_abs_theta_b": late_max_abs(t, reference["theta_b"]),
            **largest_stable_step(fmus, controller, stop_time, tick),
        }
    return study


def phi_study(
    fmus: Path, step: float, stop_time: float, tick: Callable[[str], None] | None = None
) -> dict[str, list[dict]]:
    """The late error against the boundary layer phi, for TSMC-NDO and TSMC.

    Parameters
    ----------
    fmus, step, stop_time, tick
        As for :func:`step_study`.

    Returns
    -------
    dict of str to list of dict
        Per controller, one row per :data:`STUDY_PHI`: ``phi``, ``late_max_abs_theta_b``, ``fallen``.
    """
    tick = tick or (lambda line: None)
    study = {}
    for controller in ("tsmc-ndo", "tsmc"):
        rows = []
        for phi in STUDY_PHI:
            r = _run(fmus, controller, step, stop_time, {"controller.phi": phi})
            late = late_max_abs(r["time"], r["plant.theta_b"])
            rows.append({"phi": phi, "late_max_abs_theta_b": late, "fallen": bool(r["plant.fallen"][-1])})
            tick(f"{controller}: phi = {phi:g}, late max|theta_b| = {late:.2e} rad")
        study[controller] = rows
    return study


def paper_scenario(
    fmus: str | Path,
    step: float = PAPER_STEP,
    stop_time: float = PAPER_STOP_TIME,
    progress: Callable[[float], None] | None = None,
) -> PaperResult:
    """Co-simulate the paper's scenario for the three controllers; compute the references and the metrics.

    Parameters
    ----------
    fmus : str or pathlib.Path
        Directory of the built FMUs (:func:`~.build.ensure_fmus`).
    step : float, optional
        Communication step [s].
    stop_time : float, optional
        End time [s].
    progress : callable, optional
        Receives the fraction of the TSMC-NDO co-simulation done.

    Returns
    -------
    PaperResult
        Without the studies (:func:`paper_studies` adds them).

    Raises
    ------
    PaperRunError
        If a co-simulation stops early (with the runs so far).
    """
    runs: dict[str, CosimResult] = {}
    for controller in CONTROLLERS:
        r = simulate_closed_loop(
            fmus, controller, stop_time=stop_time, step=step, progress=progress if controller == "tsmc-ndo" else None
        )
        if not r.completed:
            raise PaperRunError(controller, r, runs)
        runs[controller] = r
    t = runs["tsmc-ndo"]["time"]
    ref = simulate_reference(t).columns
    ref_tsmc = simulate_reference(t, tsmc=TSMC_GAINS).columns
    metrics = {
        c: _metrics(t, cols) | {"fallen": bool(runs[c]["plant.fallen"][-1]), "u0": float(cols["u"][0])}
        for c, cols in ((c, _columns(runs[c])) for c in CONTROLLERS)
    }
    metrics["tsmc-ndo reference"] = _metrics(t, ref) | {"fallen": False}
    metrics["tsmc reference"] = _metrics(t, ref_tsmc) | {"fallen": False}
    return PaperResult(step, stop_time, runs, ref, ref_tsmc, metrics)


def paper_studies(result: PaperResult, fmus: str | Path, tick: Callable[[str], None] | None = None) -> PaperResult:
    """Add the communication-step and boundary-layer studies (a few minutes) to a :func:`paper_scenario` result.

    Parameters
    ----------
    result : PaperResult
        The scenario's result; its ``step_study`` and ``phi_study`` are set.
    fmus : str or pathlib.Path
        Directory of the built FMUs.
    tick : callable, optional
        Receives one line per finished run (about :data:`STUDY_RUNS` of them).

    Returns
    -------
    PaperResult
        ``result``.

    Raises
    ------
    CosimError
        If a run of the studies stops early.
    """
    fmus, step, stop_time = Path(fmus), result.step, result.stop_time
    references = {"tsmc-ndo": result.reference, "tsmc": result.reference_tsmc}
    result.step_study = step_study(fmus, result.runs, references, step, stop_time, tick)
    result.phi_study = phi_study(fmus, step, stop_time, tick)
    return result


__all__ = [
    "CONTROLLERS",
    "DEFAULT_FMUS",
    "DEFAULT_OUT",
    "STUDY_RUNS",
    "PaperResult",
    "PaperRunError",
    "largest_stable_step",
    "paper_scenario",
    "paper_studies",
    "phi_study",
    "step_study",
]
