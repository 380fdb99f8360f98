"""The ``mwip-cosim`` command line: a thin shell over the library functions.

Exit codes: 0 success, 1 a run or check failed, 2 usage error, 130 interrupted.
Errors are printed as one line on stderr.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from mwip_cosim import __version__
from mwip_cosim.reporting.progress import progress as progress_bar


def _parse_set(items: list[str]) -> dict[str, str]:
    parameters = {}
    for item in items:
        ref, eq, value = item.partition("=")
        if not eq or "." not in ref or not value:
            raise argparse.ArgumentTypeError(f"--set {item!r}: expected instance.variable=value, e.g. plant.mb=300")
        parameters[ref.strip()] = value.strip()
    return parameters


def cmd_build(out: str, model: list[str] | None = None, verified: bool = False) -> int:
    """``mwip-cosim build``: build and validate the FMUs (see :func:`mwip_cosim.build.build_fmus`).

    Every FMU gets ``documentation/index.html`` saying "not verified"; with ``verified``, the FMUs just
    built are verified (:func:`verification.verify`, profile ``ci``, into ``<out>/verification``) and the
    verdicts embedded in their pages (:func:`mwip_cosim.build.documentation.embed_verdicts`).

    Parameters
    ----------
    out : str
        Output directory.
    model : list of str, optional
        Build only these FMUs (with ``verified``, the verification builds the others it needs).
    verified : bool, optional
        Verify the FMUs built and embed the verdicts in their documentation.

    Returns
    -------
    int
        Exit code: 1 if ``verified`` was asked and a verifiable FMU refused the verdicts (its sources
        changed while verifying).
    """
    from mwip_cosim.build import build_fmus
    from mwip_cosim.build.documentation import PAGES, embed_verdicts, git_provenance

    # The checkout's state before the build writes anything into it.
    git = git_provenance()
    build_fmus(out, model)
    if not verified:
        return 0
    from verification import verify
    from verification.runner import CLAIM_IDS, verdict_table, verifier_tag

    # Here, not in mwip_cosim.build: the build may not import the verification (tests/test_layout.py).
    with progress_bar("verify", len(CLAIM_IDS) + 1) as bar:
        summary = verify(Path(out) / "verification", profile="ci", fmus_dir=out, progress=bar)
    print(verdict_table(summary))
    done = embed_verdicts(out, summary, git=git, quiet=False, verifier_tag=verifier_tag())
    refused = sorted(m for m, ok in done.items() if not ok and PAGES[m].claims != ())
    if refused:
        print(
            f"mwip-cosim: error: {', '.join(refused)} refused the verdicts: the sources or the verification "
            f"changed while verifying (summary source_tag {summary.get('source_tag')}, verifier_tag "
            f"{summary.get('verifier_tag')}); their pages say not verified",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_validate(fmus: str) -> int:
    """``mwip-cosim validate``: run fmpy's validator on every FMU in a directory.

    Parameters
    ----------
    fmus : str
        FMU directory.

    Returns
    -------
    int
        0 if no FMU has a problem, else 1.
    """
    from mwip_cosim.build import validate

    paths = sorted(Path(fmus).glob("*.fmu"))
    if not paths:
        raise FileNotFoundError(f"no FMU in {fmus} (build them with `python build_fmus.py --out {fmus}`)")
    failed = 0
    for path in paths:
        problems = validate(path)
        print(f"{path.name}: {'no problems' if not problems else f'{len(problems)} problem(s)'}")
        for problem in problems:
            print(f"  {problem}")
        failed += bool(problems)
    return 1 if failed else 0


def cmd_simulate(
    fmus: str,
    controller: str,
    stop_time: float,
    step: float,
    set: list[str],  # noqa: A002 - mirrors --set
    output: str,
    algorithm: str,
    quiet: bool,
) -> int:
    """``mwip-cosim simulate``: co-simulate the closed loop (see :func:`mwip_cosim.scenario.simulate_closed_loop`).

    Parameters
    ----------
    fmus : str
        FMU directory.
    controller : str
        Controller name.
    stop_time : float
        End time [s].
    step : float
        Communication step [s].
    set : list of str
        ``instance.variable=value`` items.
    output : str
        CSV file.
    algorithm : str
        ``gauss-seidel`` or ``jacobi``.
    quiet : bool
        No progress output.

    Returns
    -------
    int
        Exit code.
    """
    from mwip_cosim.scenario import simulate_closed_loop
    from mwip_cosim.scenario.metrics import late_max_abs

    parameters = _parse_set(set)
    with progress_bar(f"simulate {controller}, h = {step:g} s", enabled=not quiet, fraction=True) as bar:
        result = simulate_closed_loop(
            fmus,
            controller,
            stop_time=stop_time,
            step=step,
            parameters=parameters,
            algorithm=algorithm,
            progress=bar.fraction,
            output=output,
        )
    t = result["time"]
    if not result.completed:
        print(f"mwip-cosim: error: {result.message} (partial result, {len(t)} rows, in {output})", file=sys.stderr)
        return 130 if result.message.startswith("interrupted") else 1
    fallen = result["plant.fallen"]
    fall = f"fell at t = {t[fallen.argmax()]:.4g} s" if fallen[-1] else "did not fall"
    late = late_max_abs(t, result["plant.theta_b"])
    late = f"max|theta_b| over t >= 5 s = {late:.3e} rad" if late == late else "run shorter than 5 s"
    print(
        f"{controller}: {len(t) - 1} steps of {step:g} s in {result.wall_time:.2f} s wall; {late}; body {fall}; "
        f"wrote {output}"
    )
    return 0


def cmd_paper(out: str, fmus: str, step: float, stop_time: float, quiet: bool, no_studies: bool) -> int:
    """``mwip-cosim paper``: the paper's scenario into ``reports/paper`` (:func:`mwip_cosim.reporting.paper.run_paper`).

    Parameters
    ----------
    out : str
        Output directory.
    fmus : str
        FMU directory (built there if missing or stale).
    step : float
        Communication step [s].
    stop_time : float
        End time [s].
    quiet : bool
        No progress output.
    no_studies : bool
        Skip the communication-step and boundary-layer studies.

    Returns
    -------
    int
        Exit code.
    """
    from mwip_cosim.reporting.paper import run_paper

    with progress_bar("paper scenario, TSMC-NDO", enabled=not quiet, fraction=True) as bar:
        summary = run_paper(
            out, fmus, step=step, stop_time=stop_time, progress=bar.fraction, quiet=quiet, studies=not no_studies
        )
    m = summary["metrics"]
    print(
        f"paper scenario: max|theta_b| over t >= 5 s = {m['late_max_abs_theta_b']:.3e} rad "
        f"(continuous-time reference {m['late_max_abs_theta_b_reference']:.3e}, "
        f"ratio {m['late_ratio_to_reference']:.2f}); "
        f"wrote {out}/: {', '.join(summary['files'])}"
    )
    return 0


def _positive_int(text: str) -> int:
    """An argparse type: an integer >= 1, or one readable line."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"need at least 1, got {value}")
    return value


def _parse_X(items: list[str]) -> list[tuple[float, float, float, float]]:
    out = []
    for item in items:
        try:
            values = tuple(float(v) for v in item.split(","))
        except ValueError:
            values = ()
        if len(values) != 4:
            raise argparse.ArgumentTypeError(f"--X {item!r}: expected four numbers c1,c2,c3,c4")
        out.append(values)
    return out


def cmd_verify(
    out: str,
    profile: str | None,
    seed: int,
    box: str,
    X: list[str],
    fmus: str,
    quiet: bool,
    mutants: bool = False,
    keep_going: bool = False,
    workers: int | None = None,
    set: list[str] | None = None,
    claims: str = "",
) -> int:
    """``mwip-cosim verify``: a verdict on every claim of the paper (see :func:`verification.verify`).

    Parameters
    ----------
    out : str
        Output directory.
    profile : str or None
        ``quick``, ``ci`` or ``thorough`` (default: ``$MWIP_VERIFY_PROFILE`` or ``ci``).
    seed : int
        Seed of hypothesis and of the random simulations.
    box : str
        Body-parameter box, ``"mb=150:400,l=0.2:0.4"``; empty for the default.
    X : list of str
        Extra observer gains ``c1,c2,c3,c4`` to certify.
    fmus : str
        FMU directory (built there if missing or stale).
    quiet : bool
        No progress lines.
    mutants : bool, optional
        Then also run the mutation testing (:mod:`verification.mutants`) and report its table.
    keep_going : bool, optional
        A check that raises gives an inconclusive verdict instead of stopping the run.
    workers : int, optional
        Co-simulate the box samples on a dask LocalCluster of this many workers (the ``sweep`` extra).
    set : list of str, optional
        ``COMPONENT.NAME=VALUE`` parameters of the plant or the controller for every check that depends on
        them (:class:`verification.variant.Variant`).
    claims : str, optional
        Comma-separated claim ids to check (with the claims they take results from); empty for all.

    Returns
    -------
    int
        0 when the verification ran (whatever the verdicts), 1 on an error.
    """
    from mwip_cosim.scenario.box import UncertaintyBox
    from verification import verify
    from verification.runner import needed_claims, verdict_table
    from verification.variant import Variant

    try:
        parsed_box = UncertaintyBox.parse(box) if box else None
        variant = Variant.parse(_parse_set(set or []), parsed_box)
        selected = [c.strip() for c in claims.split(",") if c.strip()] or None
        needed = needed_claims(selected)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    from verification.mutants import MUTANTS

    # One line per claim checked, and one for the continuous-time run of the paper's scenario; with
    # --mutants one more to start the mutation run and one per run (the baseline and each mutant).
    steps = len(needed) + 1 + (len(MUTANTS) + 2 if mutants else 0)
    with progress_bar("verify", steps, enabled=not quiet) as bar:
        summary = verify(
            out,
            profile=profile,
            seed=seed,
            box=parsed_box,
            fmus_dir=fmus,
            user_X=_parse_X(X),
            progress=bar,
            mutants=mutants,
            keep_going=keep_going,
            workers=workers,
            variant=variant,
            claims=selected,
        )
    print(verdict_table(summary))
    if mutants:
        m = summary["mutations"]
        for row in m["mutants"]:
            kills = "crashed" if row["crashed"] else (", ".join(row["killed"]) or "nothing")
            print(f"mutant {row['id']}: kills {kills}")
        print(f"claims no mutant killed: {', '.join(m['claims_not_killed']) or 'none'} ({m['wall_time_s']:g} s)")
    changed = summary["variant"]["set"]
    print(
        f"profile {summary['profile']}, seed {summary['seed']}"
        + (f", variant {', '.join(f'{k}={v!r}' for k, v in changed.items())}" if changed else "")
        + f"; wrote {out}/: summary.json, report.md, report.html, junit.xml"
    )
    return 0


def cmd_lqr(Q: str, R: float, model: str) -> int:
    """``mwip-cosim lqr``: the LQR gain of the linearised model for given weights (python-control).

    Parameters
    ----------
    Q : str
        Diagonal of Q, ``"q1,q2,q3"`` for ``x = (omega_w, theta_b, omega_b)``.
    R : float
        Input weight.
    model : str
        ``nominal`` or ``true``: the model to linearise.

    Returns
    -------
    int
        Exit code.
    """
    from mwip.core import NOMINAL, TRUE
    from mwip_cosim.studies.lqr import lqr_gain

    try:
        q = [float(v) for v in Q.split(",")]
    except ValueError:
        q = []
    if len(q) != 3 or min(q) < 0 or not R > 0:
        raise argparse.ArgumentTypeError("--Q needs three non-negative numbers q1,q2,q3 and --R a positive number")
    K = lqr_gain(q, R, NOMINAL if model == "nominal" else TRUE)
    print(f"K = [{K[0]:.6g}, {K[1]:.6g}, {K[2]:.6g}]  (u = -K [omega_w, theta_b, omega_b])")
    print(f"--set controller.K1={K[0]:.10g} --set controller.K2={K[1]:.10g} --set controller.K3={K[2]:.10g}")
    return 0


def cmd_export_ssp(fmus: str, out: str, controller: str, set: list[str], stop_time: float, step: float) -> int:  # noqa: A002
    """``mwip-cosim export-ssp``: the closed loop as an SSP 1.0 package (see :func:`mwip_cosim.interop.ssp.export_ssp`).

    Parameters
    ----------
    fmus : str
        FMU directory.
    out : str
        The ``.ssp`` file.
    controller : str
        Controller name.
    set : list of str
        ``component.variable=value`` bindings.
    stop_time : float
        Default experiment end time [s].
    step : float
        Communication step [s].

    Returns
    -------
    int
        Exit code.
    """
    from mwip_cosim.interop.ssp import export_ssp

    path = export_ssp(fmus, out, controller, _parse_set(set), stop_time=stop_time, step=step)
    print(f"wrote {path}: plant + {controller}, 0-{stop_time:g} s, h = {step:g} s")
    return 0


def cmd_export_fmu(fmus: str, out: str, controller: str, set: list[str], step: float, fmi: int) -> int:  # noqa: A002
    """``mwip-cosim export-fmu``: the closed loop as one FMU (see :func:`mwip_cosim.interop.container.export_fmu`).

    Parameters
    ----------
    fmus : str
        FMU directory.
    out : str
        The ``.fmu`` file; its stem is the model identifier.
    controller : str
        Controller name.
    set : list of str
        ``component.variable=value`` start values.
    step : float
        The container's communication step [s].
    fmi : int
        FMI version of the container, 2 or 3.

    Returns
    -------
    int
        Exit code.
    """
    from mwip_cosim.interop.container import export_fmu

    values = _parse_set(set)
    path = export_fmu(fmus, out, controller, values, step=step, fmi=fmi)
    print(f"wrote {path}: FMI {fmi}.0 co-simulation, plant + {controller} inside, h = {step:g} s")
    from fmpy import read_model_description

    exposed = {v.name for v in read_model_description(str(path)).modelVariables}
    built_in = [f"{k}={v}" for k, v in values.items() if k not in exposed]
    if built_in:
        print("built in, not parameters of the FMU: " + ", ".join(built_in))
    return 0


def cmd_crosscheck(
    fmus: str, controller: str, stop_time: float, step: float, out: str, masters: list[str] | None, quiet: bool
) -> int:
    """``mwip-cosim crosscheck``: the closed loop in our master, fmpy's SSP master and libcosim, side by side.

    See :func:`mwip_cosim.interop.crosscheck.crosscheck`.

    Parameters
    ----------
    fmus : str
        FMU directory.
    controller : str
        Controller name.
    stop_time : float
        End time [s].
    step : float
        Communication step [s].
    out : str
        Output directory.
    masters : list of str or None
        Masters to run (default all).
    quiet : bool
        No progress output.

    Returns
    -------
    int
        0 if every master agrees with ours within the stated tolerances, else 1.
    """
    from mwip_cosim.interop.crosscheck import MASTERS, crosscheck
    from mwip_cosim.reporting.crosscheck import crosscheck_table, write_crosscheck

    with progress_bar("crosscheck", enabled=not quiet) as bar:
        report = crosscheck(
            fmus, controller, stop_time=stop_time, step=step, out=out, masters=masters or list(MASTERS), progress=bar
        )
    write_crosscheck(report, Path(out))
    print(crosscheck_table(report))
    print(f"wrote {Path(out) / 'crosscheck.md'}")
    if not report.agrees:
        print(f"mwip-cosim: error: {report.disagreement()}", file=sys.stderr)
        return 1
    return 0


def cmd_fmi_cross_check(fmus: str, out: str) -> int:
    """``mwip-cosim fmi-cross-check``: see :func:`mwip_cosim.interop.fmi_cross_check.write_cross_check`.

    Parameters
    ----------
    fmus : str
        FMU directory.
    out : str
        Root of the cross-check tree.

    Returns
    -------
    int
        Exit code.
    """
    from mwip_cosim.interop.fmi_cross_check import write_cross_check

    for d in write_cross_check(fmus, out):
        print(f"wrote {d}")
    return 0


def cmd_bench(
    fmus: str,
    out: str,
    repeats: int,
    stop_time: float,
    step: float,
    verify: list[str],
    quiet: bool,
    sweep_samples: int = 64,
    against: list[str] | None = None,
) -> int:
    """``mwip-cosim bench``: every master on the same FMUs (see :func:`mwip_cosim.reporting.bench.run_bench`).

    Parameters
    ----------
    fmus : str
        FMU directory.
    out : str
        Output directory.
    repeats : int
        Runs per measurement.
    stop_time : float
        Horizon [s].
    step : float
        Communication step [s].
    verify : list of str
        Verification profiles to time.
    quiet : bool
        No progress output.
    sweep_samples : int, optional
        Samples of 10 s of the sweep's efficiency measurement (0: not measured).
    against : list of str, optional
        ``[cli, fmus]`` of another build, whose ``simulate`` process is timed beside ours.

    Returns
    -------
    int
        Exit code (0: measured; the goals are reported, not enforced).
    """
    from mwip_cosim.reporting.bench import bench_markdown, run_bench

    if repeats < 1:
        raise argparse.ArgumentTypeError(f"--repeats {repeats}: need at least 1")
    if sweep_samples < 0:
        raise argparse.ArgumentTypeError(f"--sweep-samples {sweep_samples}: need 0 (not measured) or more")
    if against is not None:
        cli, other_fmus = against
        if shutil.which(cli) is None:
            raise FileNotFoundError(f"--against {cli}: no such executable")
        if not Path(other_fmus, "MwipPlant.fmu").is_file():
            raise FileNotFoundError(f"--against {cli} {other_fmus}: no MwipPlant.fmu there")
    with progress_bar("bench", enabled=not quiet) as bar:
        report = run_bench(
            fmus,
            out,
            repeats=repeats,
            stop_time=stop_time,
            step=step,
            verify_profiles=tuple(verify),
            progress=bar,
            sweep_samples=sweep_samples,
            against=None if against is None else (against[0], against[1]),
        )
    print(bench_markdown(report))
    print(f"wrote {Path(out) / 'bench.md'}, bench.json, bench.png")
    return 0


def cmd_sweep(
    fmus: str,
    out: str,
    samples: int,
    workers: int,
    scheduler: str | None,
    seed: int,
    stop_time: float,
    step: float,
    controller: str,
    box: str,
    quiet: bool,
) -> int:
    """``mwip-cosim sweep``: Monte Carlo co-simulations on dask (see :func:`mwip_cosim.studies.sweep.sweep`).

    Parameters
    ----------
    fmus : str
        FMU directory.
    out : str
        Output directory.
    samples : int
        Number of samples.
    workers : int
        Local dask workers.
    scheduler : str or None
        Address of an existing scheduler.
    seed : int
        Seed of the sample.
    stop_time : float
        End time [s].
    step : float
        Communication step [s].
    controller : str
        A controller name or ``all``.
    box : str
        Ranges that replace the default box.
    quiet : bool
        No progress output.

    Returns
    -------
    int
        Exit code.
    """
    from mwip_cosim.extras import SWEEP, require_extra
    from mwip_cosim.reporting.sweep import write_report
    from mwip_cosim.scenario.box import CONTROLLER_NAMES, parse_box
    from mwip_cosim.studies.sweep import sweep

    if workers < 1:
        raise argparse.ArgumentTypeError(f"--workers {workers}: need at least 1")
    controllers = CONTROLLER_NAMES if controller == "all" else (controller,)
    ranges = parse_box(box)
    require_extra(SWEEP, "sweep", "mwip-cosim sweep")  # before the progress bar opens
    with progress_bar(f"sweep of {samples} samples", samples * len(controllers), enabled=not quiet) as bar:
        # In the order of sweep's parameters, which have these names.
        table = sweep(fmus, out, samples, seed, controllers, stop_time, step, workers, scheduler, ranges, bar.count)
    import pandas as pd

    frame = pd.read_parquet(table)
    write_report(frame, Path(out), ranges)
    print(
        f"{len(frame)} rows in {table} ({int(frame['success'].sum())} balanced, "
        f"{int((~frame['success'].astype(bool)).sum())} fell or failed); report {Path(out) / 'report.md'}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``mwip-cosim``.

    Returns
    -------
    argparse.ArgumentParser
        The parser, one subparser per subcommand.
    """
    from mwip_cosim.interop.crosscheck import MASTERS as CROSSCHECK_MASTERS
    from mwip_cosim.scenario import CONTROLLERS, PAPER_STEP, PAPER_STOP_TIME

    parser = argparse.ArgumentParser(
        prog="mwip-cosim",
        description="Co-simulation of the MWIP FMUs (Ri et al., Math. Probl. Eng. 2014, 284216).",
    )
    parser.add_argument("-V", "--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")

    p = sub.add_parser("build", help="build and validate every FMU")
    p.add_argument("--out", default="build/fmus", help="output directory (default build/fmus)")
    p.add_argument("--model", action="append", help="build only this FMU (repeatable)")
    p.add_argument(
        "--verified",
        action="store_true",
        help="verify the FMUs built (profile ci, into OUT/verification) and embed the verdicts in their "
        "documentation/index.html",
    )
    p.set_defaults(execute=cmd_build)

    p = sub.add_parser("validate", help="run fmpy's validator on the FMUs of a directory")
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.set_defaults(execute=cmd_validate)

    p = sub.add_parser("simulate", help="co-simulate the plant FMU with a controller FMU")
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.add_argument("--controller", default="tsmc-ndo", choices=sorted(CONTROLLERS), help="controller FMU")
    p.add_argument("--stop-time", type=float, default=PAPER_STOP_TIME, help="end time [s] (default %(default)g)")
    p.add_argument("--step", type=float, default=PAPER_STEP, help="communication step [s] (default %(default)g)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="INSTANCE.VAR=VALUE",
        help="start value of a parameter or input, e.g. plant.mb=300 or controller.phi=0.1 (repeatable)",
    )
    p.add_argument("--output", default="reports/simulate.csv", help="CSV result file (default reports/simulate.csv)")
    p.add_argument("--algorithm", default="gauss-seidel", choices=["gauss-seidel", "jacobi"], help="exchange scheme")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(execute=cmd_simulate)

    p = sub.add_parser("export-ssp", help="write the closed loop as an SSP 1.0 package (FMUs, SSD, bindings)")
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.add_argument("--out", required=True, metavar="FILE.ssp", help="the package to write")
    p.add_argument("--controller", default="tsmc-ndo", choices=sorted(CONTROLLERS), help="controller FMU")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="COMPONENT.VAR=VALUE",
        help="parameter binding, e.g. plant.mb=300; the controller's input start values follow plant.*0",
    )
    p.add_argument("--stop-time", type=float, default=PAPER_STOP_TIME, help="default experiment end time [s]")
    p.add_argument("--step", type=float, default=PAPER_STEP, help="communication step [s] (default %(default)g)")
    p.set_defaults(execute=cmd_export_ssp)

    p = sub.add_parser(
        "export-fmu",
        help="write the closed loop as one co-simulation FMU (fmu-manipulation-toolbox's container, FMI 2.0 or 3.0)",
    )
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.add_argument(
        "--out", default="MwipClosedLoop.fmu", metavar="NAME.fmu", help="the FMU to write (default %(default)s)"
    )
    p.add_argument("--controller", default="tsmc-ndo", choices=sorted(CONTROLLERS), help="controller FMU")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="COMPONENT.VAR=VALUE",
        help="a value built into the FMU, e.g. plant.mb=300 (it is then no parameter of the FMU; the others are)",
    )
    p.add_argument(
        "--step", type=float, default=PAPER_STEP, help="internal communication step [s] (default %(default)g)"
    )
    p.add_argument("--fmi", type=int, default=2, choices=[2, 3], help="FMI version of the container (default 2)")
    p.set_defaults(execute=cmd_export_fmu)

    p = sub.add_parser(
        "crosscheck",
        help="the closed loop in our master, fmpy's SSP master, libcosim and masters that initialize as other tools do",
    )
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.add_argument("--controller", default="tsmc-ndo", choices=sorted(CONTROLLERS), help="controller FMU")
    p.add_argument("--stop-time", type=float, default=PAPER_STOP_TIME, help="end time [s] (default %(default)g)")
    p.add_argument("--step", type=float, default=PAPER_STEP, help="communication step [s] (default %(default)g)")
    p.add_argument("--out", default="reports/crosscheck", help="output directory (default reports/crosscheck)")
    p.add_argument(
        "--master",
        dest="masters",
        action="append",
        choices=list(CROSSCHECK_MASTERS),
        help="run only this master (repeatable; default all of them)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(execute=cmd_crosscheck)

    p = sub.add_parser(
        "fmi-cross-check", help="FMI cross-check artefacts of every FMU (X.fmu, X_in/_ref.csv, X_ref.opt)"
    )
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.add_argument(
        "--out", default="reports/fmi-cross-check", help="root of the tree (default reports/fmi-cross-check)"
    )
    p.set_defaults(execute=cmd_fmi_cross_check)

    p = sub.add_parser("bench", help="cost per step of our master, the FMI-call floor, fmpy's SSP master, libcosim")
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.add_argument("--out", default="reports/perf", help="output directory (default reports/perf)")
    p.add_argument("--repeats", type=int, default=3, help="runs per measurement; medians are reported (default 3)")
    p.add_argument("--stop-time", type=float, default=PAPER_STOP_TIME, help="horizon [s] (default 30)")
    p.add_argument("--step", type=float, default=PAPER_STEP, help="communication step [s] (default %(default)g)")
    p.add_argument("--verify", action="append", default=[], choices=["ci", "thorough"], help="also time verify")
    p.add_argument(
        "--sweep-samples",
        type=int,
        default=64,
        metavar="N",
        help="samples of 10 s of the sweep's efficiency, 2 workers against 1 (default 64; 0: not measured)",
    )
    p.add_argument(
        "--against",
        nargs=2,
        metavar=("CLI", "FMUS"),
        help="also time `simulate` of another build beside ours: its mwip-cosim executable and its FMU directory",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(execute=cmd_bench)

    p = sub.add_parser("sweep", help="Monte Carlo co-simulations over the uncertainty box, on dask")
    p.add_argument("--samples", type=int, required=True, help="number of samples")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2, help="workers of a local dask cluster (default 2)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use an existing dask scheduler")
    p.add_argument("--seed", type=int, default=0, help="seed of the scrambled Sobol sequence (default 0)")
    p.add_argument("--stop-time", type=float, default=PAPER_STOP_TIME, help="end time [s] (default %(default)g)")
    p.add_argument("--step", type=float, default=PAPER_STEP, help="communication step [s] (default %(default)g)")
    p.add_argument("--controller", default="tsmc-ndo", choices=[*sorted(CONTROLLERS), "all"], help="controller(s)")
    p.add_argument("--box", default="", help="ranges replacing the default box, e.g. mb=150:400,theta_b0=-0.3:0.3")
    p.add_argument("--fmus", default="build/fmus", help="FMU directory (default build/fmus)")
    p.add_argument("--out", required=True, help="output directory (results.parquet, report.md)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(execute=cmd_sweep)

    p = sub.add_parser("paper", help="the paper's study: 3 controllers, Figs. 2-6, metrics, studies into reports/paper")
    p.add_argument("--out", default="reports/paper", help="output directory (default reports/paper)")
    p.add_argument("--fmus", default="build/fmus", help="FMU directory; built there if missing or stale")
    p.add_argument("--step", type=float, default=PAPER_STEP, help="communication step [s] (default %(default)g)")
    p.add_argument("--stop-time", type=float, default=PAPER_STOP_TIME, help="end time [s] (default %(default)g)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--no-studies", action="store_true", help="skip the step and boundary-layer studies (minutes)")
    p.set_defaults(execute=cmd_paper)

    p = sub.add_parser("lqr", help="LQR gain of the linearised model for given Q and R (for --controller lqr)")
    p.add_argument("--Q", default="1,1000,10", help="diagonal of Q for (omega_w, theta_b, omega_b)")
    p.add_argument("--R", type=float, default=1.0, help="input weight R > 0")
    p.add_argument("--model", choices=["nominal", "true"], default="nominal", help="model to linearise")
    p.set_defaults(execute=cmd_lqr)

    p = sub.add_parser("verify", help="a machine verdict, with evidence, on every claim of the paper")
    p.add_argument("--out", default="reports/verification", help="output directory (default reports/verification)")
    p.add_argument(
        "--profile", choices=["quick", "ci", "thorough"], default=None, help="hypothesis effort (default ci)"
    )
    p.add_argument("--seed", type=int, default=20141, help="seed of hypothesis and of the random simulations")
    p.add_argument("--box", default="", help="body-parameter box, e.g. mb=150:400,Ib=40:80,l=0.2:0.4")
    p.add_argument("--X", action="append", default=[], metavar="C1,C2,C3,C4", help="also certify this observer gain")
    p.add_argument("--fmus", default="build/fmus", help="FMU directory; built there if missing or stale")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--mutants",
        action="store_true",
        help="then plant each defect of verification.mutants in a temporary copy of mwip.core, rerun the "
        "verification on it (profile quick, same seed, two at a time; about 5 minutes) and report which "
        "claims' verdicts each defect moves, and which claims none moves (summary.json 'mutations')",
    )
    p.add_argument(
        "--keep-going",
        action="store_true",
        help="a check that raises gives an inconclusive verdict (the exception as reason) instead of stopping "
        "the run; each mutant's run uses it",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="co-simulate the box samples of the FMU claims on a dask LocalCluster of N workers (needs the "
        "sweep extra); default: in this process",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="COMPONENT.NAME=VALUE",
        help="a parameter of the plant or the controller FMU (e.g. controller.gamma=5, plant.mb=300; repeatable) "
        "for every check that depends on it; the report lists which claims depend on which parameters",
    )
    p.add_argument(
        "--claims",
        default="",
        metavar="ID,ID",
        help="check only these claims (and those whose results they take), e.g. balance_box,observer_lmi",
    )
    p.set_defaults(execute=cmd_verify)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``mwip-cosim`` console script.

    Parameters
    ----------
    argv : list of str, optional
        Arguments; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        The exit code.
    """
    from mwip_cosim.build import BuildError
    from mwip_cosim.master import CosimError

    parser = build_parser()
    args = vars(parser.parse_args(argv))
    execute = args.pop("execute", None)
    if execute is None:
        parser.print_help()
        return 2
    try:
        return execute(**args)
    except argparse.ArgumentTypeError as exc:
        parser.print_usage(sys.stderr)
        print(f"mwip-cosim: error: {exc}", file=sys.stderr)
        return 2
    except (CosimError, BuildError, FileNotFoundError, ValueError) as exc:
        print(f"mwip-cosim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("mwip-cosim: interrupted", file=sys.stderr)
        return 130


def console() -> None:
    """The console script ``mwip-cosim``: :func:`main`, its return value as the exit status."""
    sys.exit(main())


if __name__ == "__main__":
    console()
