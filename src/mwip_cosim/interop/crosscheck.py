"""The closed loop in several masters, side by side: ours, fmpy's SSP master, libcosim, and masters of our own.

Every master runs the same FMU files with the same connections; fmpy's,
libcosim's and ``ssp-named-set`` run them from the package of
:func:`~.ssp.export_ssp`, as their users load it. They differ in the
exchange at a communication point:

============  ============  =====================================================
master        exchange      what it means for the loop
============  ============  =====================================================
mwip-cosim    Gauss-Seidel  the plant's outputs at ``t_k`` reach the controller,
                            its ``u`` reaches the plant before the plant steps
libcosim      Jacobi        ``u`` reaches the plant one step later (a delay of
                            ``h``); initial values are exchanged in
                            Initialization Mode
fmpy SSP      Jacobi        the same, and every input is 0.0 at the first step
============  ============  =====================================================

``ssp-named-set`` runs the same package in our master with exactly one
parameter set applied, selected by name (:func:`~.ssp.simulate_ssp_named`), as
some SSP engines do: it must give our run bit for bit. ``container`` is the
closed loop as one FMU (:func:`~.container.export_fmu`, fmu-manipulation-
toolbox's container, which steps the plant first) in fmpy's ``simulate_fmu``.

A Jacobi step delays ``u`` by one communication step. That is a first-order
effect in ``h``: it moves the transient by up to about 2e-4 rad and the late
precision (``max |theta_b|`` over ``5 s <= t``) by well under 1 %. Our
master also runs Jacobi; libcosim must reproduce that run to rounding.

Tolerances, against our Gauss-Seidel run (see :data:`TOLERANCES`):

- late precision within 5 %. The step study shows what 5 % separates: going
  from 1 ms to 2 ms raises it by 57 %; an exchange defect (the controller
  starting from a zero state, an input wired twice) moves it by 50 % or more;
- ``max |delta theta_b|`` below 1e-3 rad over the run, 5e-5 rad after 5 s;
- libcosim against our Jacobi run: ``max |delta|`` below 1e-9 in every
  Real output (the same algorithm in two implementations);
- the masters of :mod:`~mwip_cosim.interop.peers` that write zeros before
  initialization: ``zeroed-inputs`` to the late checks only (its first torque
  comes from the zeros, which moves the transient by about 1e-3 rad), and
  ``zeroed-inputs-jacobi`` reported, not judged (:data:`NOT_JUDGED`).
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mwip_cosim.extras import CONTAINER, LIBCOSIM, require_extra
from mwip_cosim.master import CosimError
from mwip_cosim.scenario import PAPER_STEP, PAPER_STOP_TIME, STATES, simulate_closed_loop
from mwip_cosim.scenario.metrics import late_max_abs

#: The masters ``mwip-cosim crosscheck`` runs, in table order: ours, two other tools', and masters of our own
#: that initialize as some tools do (:mod:`mwip_cosim.interop.peers`).
MASTERS = (
    "mwip-cosim",
    "fmpy-ssp",
    "libcosim",
    "ssp-named-set",
    "container",
    "real-only",
    "zeroed-inputs",
    "zeroed-inputs-jacobi",
)

#: Masters reported beside the others but not held to :data:`TOLERANCES`, with the reason.
NOT_JUDGED = {
    "zeroed-inputs-jacobi": "its first step sees zeros: the controller designs from x(0) = 0 (as good as that sample)",
}

#: Masters held to some of the checks only: the first torque of a master that writes zeros before initialization
#: is computed from them, which moves the transient (by about 1e-3 rad), not the late precision.
JUDGED_ON = {"zeroed-inputs": ("late_rel", "theta_b_late")}

#: Agreement with our Gauss-Seidel run; see the module notes for why these values.
TOLERANCES = {
    "late_rel": 0.05,
    "theta_b_all": 1e-3,  # rad
    "theta_b_late": 5e-5,  # rad, t >= 5 s
    "same_algorithm": 1e-9,  # libcosim vs our Jacobi run, every Real output
}

#: The compared signals.
SIGNALS = (*(f"plant.{name}" for name in STATES), "controller.u")


@dataclass
class MasterRun:
    """One master's run, on the communication points ``t_1 ... t_N`` (fmpy records no ``t_0``).

    Attributes
    ----------
    master : str
        Its name in the table.
    exchange : str
        ``Gauss-Seidel`` or ``Jacobi``.
    time : numpy.ndarray
        The communication points [s].
    signals : dict of str to numpy.ndarray
        :data:`SIGNALS` at those points.
    wall_time : float
        Wall time of the run [s].
    late : float
        ``max |theta_b|`` over ``t >= 5 s`` [rad].
    checks : dict of str to float
        The measured differences from our Gauss-Seidel run.
    failures : list of str
        The checks outside :data:`TOLERANCES`.
    not_judged : str
        Why the run is not held to the tolerances (:data:`NOT_JUDGED`); empty when it is.
    """

    master: str
    exchange: str
    time: np.ndarray
    signals: dict[str, np.ndarray]
    wall_time: float
    late: float = math.nan
    checks: dict[str, float] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    not_judged: str = ""


@dataclass
class CrosscheckReport:
    """The runs and their agreement with our Gauss-Seidel master.

    Attributes
    ----------
    controller : str
        The controller.
    step : float
        Communication step [s].
    stop_time : float
        End time [s].
    runs : list of MasterRun
        Ours (Gauss-Seidel) first.
    """

    controller: str
    step: float
    stop_time: float
    runs: list[MasterRun]

    @property
    def agrees(self) -> bool:
        """True if every master is within :data:`TOLERANCES`."""
        return not any(run.failures for run in self.runs)

    def disagreement(self) -> str:
        """One line naming every check outside its tolerance.

        Returns
        -------
        str
            Empty if all agree.
        """
        return "; ".join(f"{run.master}: {f}" for run in self.runs for f in run.failures)

    def to_json(self) -> dict:
        """The report as plain data.

        Returns
        -------
        dict
            Settings, tolerances and one entry per master.
        """
        return {
            "controller": self.controller,
            "step": self.step,
            "stop_time": self.stop_time,
            "tolerances": TOLERANCES,
            "agrees": self.agrees,
            "runs": [
                {
                    "master": r.master,
                    "exchange": r.exchange,
                    "late_max_abs_theta_b": r.late,
                    "checks": r.checks,
                    "wall_time": r.wall_time,
                    "failures": r.failures,
                    "not_judged": r.not_judged,
                }
                for r in self.runs
            ],
        }


def _ours(fmus: str | Path, controller: str, stop_time: float, step: float, algorithm: str) -> MasterRun:
    t0 = time.perf_counter()
    result = simulate_closed_loop(fmus, controller, stop_time=stop_time, step=step, algorithm=algorithm)
    wall = time.perf_counter() - t0
    if not result.completed:
        raise CosimError(f"mwip-cosim ({algorithm}): {result.message}")
    signals = {name: result[name][1:] for name in SIGNALS}
    return MasterRun(
        "mwip-cosim" if algorithm == "gauss-seidel" else "mwip-cosim (Jacobi)",
        algorithm.title(),
        result["time"][1:],
        signals,
        wall,
    )


def _fmpy_ssp(ssp: Path) -> MasterRun:
    from mwip_cosim.interop.ssp import simulate_ssp_fmpy

    t0 = time.perf_counter()
    result = simulate_ssp_fmpy(ssp)
    wall = time.perf_counter() - t0
    return MasterRun("fmpy-ssp", "Jacobi", result["time"], {n: result[n] for n in SIGNALS}, wall)


def _ssp_named(ssp: Path) -> MasterRun:
    from mwip_cosim.interop.ssp import simulate_ssp_named

    t0 = time.perf_counter()
    result = simulate_ssp_named(ssp)
    wall = time.perf_counter() - t0
    if not result.completed:
        raise CosimError(f"ssp-named-set: {result.message}")
    return MasterRun("ssp-named-set", "Gauss-Seidel", result["time"][1:], {n: result[n][1:] for n in SIGNALS}, wall)


def _container(fmus: str | Path, controller: str, stop_time: float, step: float, out: Path) -> MasterRun:
    from fmpy import simulate_fmu

    from mwip_cosim.interop.container import CONTAINER_FMU, export_fmu

    path = export_fmu(fmus, out / CONTAINER_FMU, controller, step=step, stop_time=stop_time)
    t0 = time.perf_counter()
    r = simulate_fmu(str(path), stop_time=stop_time, step_size=step, output_interval=step, output=list(SIGNALS))
    wall = time.perf_counter() - t0
    n = round(stop_time / step)
    return MasterRun(
        "container", "sequential, plant first", r["time"][1 : n + 1], {k: r[k][1 : n + 1] for k in SIGNALS}, wall
    )


def _libcosim(ssp: Path) -> MasterRun:
    from mwip_cosim.interop.libcosim import simulate_libcosim_ssp

    t0 = time.perf_counter()
    result = simulate_libcosim_ssp(ssp)
    wall = time.perf_counter() - t0
    return MasterRun("libcosim", "Jacobi", result["time"][1:], {n: result[n][1:] for n in SIGNALS}, wall)


def _peer(fmus: str | Path, controller: str, stop_time: float, step: float, behaviour: str) -> MasterRun:
    from mwip_cosim.interop.peers import simulate_peer

    t0 = time.perf_counter()
    result = simulate_peer(fmus, behaviour, controller, stop_time, step)
    wall = time.perf_counter() - t0
    exchange = {"real-only": "Gauss-Seidel", "zeroed-inputs": "Gauss-Seidel, plant first"}.get(behaviour, "Jacobi")
    return MasterRun(behaviour, exchange, result["time"], {n: result[n] for n in SIGNALS}, wall)


def compare(
    reference: MasterRun, run: MasterRun, jacobi: MasterRun | None = None, judged: Sequence[str] | None = None
) -> None:
    """Fill ``run.checks`` and ``run.failures`` against the reference (our Gauss-Seidel run).

    Parameters
    ----------
    reference : MasterRun
        Our Gauss-Seidel run.
    run : MasterRun
        Another master's run on the same communication points.
    jacobi : MasterRun, optional
        Our Jacobi run; libcosim must reproduce it to rounding.
    judged : sequence of str, optional
        The keys of :data:`TOLERANCES` the run is held to (default all); the others are measured only.
    """
    if run.time.shape != reference.time.shape or not np.allclose(run.time, reference.time, rtol=0, atol=1e-9):
        run.failures.append(f"different communication points ({len(run.time)} against {len(reference.time)})")
        return
    late = run.time >= 5.0 - 1e-9
    d_theta = np.abs(run.signals["plant.theta_b"] - reference.signals["plant.theta_b"])
    run.checks["late_rel"] = run.late / reference.late - 1.0
    run.checks["theta_b_all"] = float(d_theta.max())
    if late.any():
        run.checks["theta_b_late"] = float(d_theta[late].max())
        d_u = np.abs(run.signals["controller.u"] - reference.signals["controller.u"])
        run.checks["u_late"] = float(d_u[late].max())
    tol = TOLERANCES
    judged = set(TOLERANCES if judged is None else judged)
    if "late_rel" in judged and not abs(run.checks["late_rel"]) <= tol["late_rel"]:
        run.failures.append(f"late precision {run.checks['late_rel']:+.1%} from ours (tolerance {tol['late_rel']:.0%})")
    if "theta_b_all" in judged and not run.checks["theta_b_all"] <= tol["theta_b_all"]:
        run.failures.append(f"max|dtheta_b| = {run.checks['theta_b_all']:.2e} rad > {tol['theta_b_all']:g}")
    if "theta_b_late" in judged and late.any() and not run.checks["theta_b_late"] <= tol["theta_b_late"]:
        run.failures.append(f"max|dtheta_b| after 5 s = {run.checks['theta_b_late']:.2e} rad > {tol['theta_b_late']:g}")
    if jacobi is not None:
        same = max(float(np.max(np.abs(run.signals[n] - jacobi.signals[n]))) for n in SIGNALS)
        run.checks["vs_our_jacobi"] = same
        if not same <= tol["same_algorithm"]:
            run.failures.append(f"differs from our Jacobi run by {same:.2e} > {tol['same_algorithm']:g}")


def crosscheck(
    fmus: str | Path,
    controller: str = "tsmc-ndo",
    stop_time: float = PAPER_STOP_TIME,
    step: float = PAPER_STEP,
    out: str | Path | None = "reports/crosscheck",
    masters: Sequence[str] = MASTERS,
    progress: Callable[[str], None] | None = None,
) -> CrosscheckReport:
    """Run the closed loop in each master and compare it with ours.

    Parameters
    ----------
    fmus : str or pathlib.Path
        Directory of the built FMUs.
    controller : str, optional
        A key of :data:`~.scenario.CONTROLLERS`.
    stop_time : float, optional
        End time [s].
    step : float, optional
        Communication step [s].
    out : str or pathlib.Path or None, optional
        Directory for ``closed_loop.ssp``, the package fmpy's master runs (None: a temporary one). The
        report itself is :func:`mwip_cosim.reporting.crosscheck.write_crosscheck`'s.
    masters : sequence of str, optional
        Subset of :data:`MASTERS`; ours always runs, as the reference.
    progress : callable, optional
        Receives one line per master started.

    Returns
    -------
    CrosscheckReport
        The runs and their agreement.
    """
    unknown = set(masters) - set(MASTERS)
    if unknown:
        raise CosimError(f"unknown master(s) {', '.join(sorted(unknown))}; choose from {', '.join(MASTERS)}")
    if "libcosim" in masters:  # before the runs of the other masters, not after them
        require_extra(LIBCOSIM, "interop", "the libcosim run of mwip-cosim crosscheck (--master fmpy-ssp runs without)")
    if "container" in masters:
        require_extra(
            CONTAINER, "interop", "the container run of mwip-cosim crosscheck (--master fmpy-ssp runs without)"
        )
    say = progress or (lambda line: None)
    say(f"crosscheck: mwip-cosim (Gauss-Seidel), {controller}, {stop_time:g} s at h = {step:g} s")
    ours = _ours(fmus, controller, stop_time, step, "gauss-seidel")
    runs = [ours]
    jacobi = None
    if "libcosim" in masters or "fmpy-ssp" in masters:
        say("crosscheck: mwip-cosim (Jacobi)")
        jacobi = _ours(fmus, controller, stop_time, step, "jacobi")
        runs.append(jacobi)
    with tempfile.TemporaryDirectory() as tmp:
        ssp = Path(out) / "closed_loop.ssp" if out is not None else Path(tmp) / "closed_loop.ssp"
        if {"fmpy-ssp", "libcosim", "ssp-named-set"} & set(masters):
            from mwip_cosim.interop.ssp import export_ssp

            export_ssp(fmus, ssp, controller, stop_time=stop_time, step=step)
        if "fmpy-ssp" in masters:
            say(f"crosscheck: fmpy.ssp.simulate_ssp on {ssp.name}")
            runs.append(_fmpy_ssp(ssp))
        if "libcosim" in masters:
            say(f"crosscheck: libcosim (libcosimpy) on {ssp.name}")
            runs.append(_libcosim(ssp))
        if "ssp-named-set" in masters:
            say(f"crosscheck: {ssp.name} in our master, one named parameter set applied")
            runs.append(_ssp_named(ssp))
        if "container" in masters:
            say("crosscheck: the closed loop as one FMU (mwip-cosim export-fmu) in fmpy's simulate_fmu")
            runs.append(_container(fmus, controller, stop_time, step, ssp.parent))
    for behaviour in ("real-only", "zeroed-inputs", "zeroed-inputs-jacobi"):
        if behaviour in masters:
            say(f"crosscheck: {behaviour} (a master of our own, mwip_cosim.interop.peers)")
            runs.append(_peer(fmus, controller, stop_time, step, behaviour))
    for run in runs:
        run.late = late_max_abs(run.time, run.signals["plant.theta_b"])
    for run in runs[1:]:
        compare(ours, run, jacobi if run.master == "libcosim" else None, JUDGED_ON.get(run.master))
        if run.master in NOT_JUDGED:
            run.not_judged, run.failures = NOT_JUDGED[run.master], []
    return CrosscheckReport(controller, step, stop_time, runs)
