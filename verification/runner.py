"""Run every check and write the report: ``mwip-cosim verify``."""

from __future__ import annotations

import hashlib
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from mwip_cosim.scenario import PAPER, Scenario
from mwip_cosim.scenario.box import UncertaintyBox
from mwip_cosim.scenario.metrics import sampled_disturbance

from .bounds import claim_a_positive, claim_q_positive
from .claims import INCONCLUSIVE, Claim
from .fmu_box import (
    claim_balance_box,
    claim_internal_dynamics_fmu,
    claim_lyapunov_decrease_fmu,
    claim_observer_convergence_fmu,
    claim_reaching_time_fmu,
    claim_ultimate_boundedness_fmu,
    run_box,
)
from .lmi import claim_observer_lmi
from .lyapunov import claim_lyapunov_decrease
from .profiles import select_profile
from .simulation import (
    claim_assumption1_paper_scenario,
    claim_finite_time_convergence,
    claim_internal_dynamics,
    claim_observer_convergence,
    claim_reaching_time,
    inprocess_run,
    paper_run,
    reaching_cases,
    sgn_surface_evidence,
    wheel_horizon,
)
from .symbolic import claim_surface_dynamics_eq29
from .variant import Variant, VariantView

#: Every claim the suite gives a verdict on, in report order.
CLAIM_IDS = (
    "A_positive",
    "Q_positive",
    "lyapunov_decrease",
    "surface_dynamics_eq29",
    "observer_lmi",
    "observer_convergence",
    "reaching_time",
    "finite_time_convergence",
    "internal_dynamics",
    "assumption1_paper_scenario",
    # Through the FMUs, over the box (verification.fmu_box).
    "lyapunov_decrease_fmu",
    "reaching_time_fmu",
    "ultimate_boundedness_fmu",
    "balance_box",
    "observer_convergence_fmu",
    "internal_dynamics_fmu",
)

#: The inputs each claim's check reads (keys of :data:`verification.variant.INPUTS`): a check sees only
#: these (:meth:`~verification.variant.Variant.view`), and the report's dependency table is made from them.
CLAIM_INPUTS: dict[str, tuple[str, ...]] = {
    "A_positive": ("box", "nominal"),
    "Q_positive": ("box", "nominal", "plant"),
    "lyapunov_decrease": ("box", "gains", "nominal", "plant"),
    # Symbolic in every parameter.
    "surface_dynamics_eq29": (),
    "observer_lmi": ("X", "nominal"),
    # Its certificate is observer_lmi's (X, nominal); its runs are the paper's loop and matched ones.
    "observer_convergence": ("gains", "nominal", "plant", "x0", "disturbance"),
    "reaching_time": ("gains", "nominal", "plant", "x0", "disturbance"),
    "finite_time_convergence": ("gains", "nominal", "plant", "x0", "disturbance", "max_substep"),
    "internal_dynamics": ("gains", "nominal", "plant", "x0", "disturbance", "max_substep"),
    "assumption1_paper_scenario": ("fmu_parameters", "gains", "nominal", "plant", "disturbance"),
    "lyapunov_decrease_fmu": ("box", "box_fmu_parameters", "gains"),
    "reaching_time_fmu": ("box", "box_fmu_parameters", "gains"),
    "ultimate_boundedness_fmu": ("box", "box_fmu_parameters", "gains"),
    "balance_box": ("box", "box_fmu_parameters", "gains"),
    "observer_convergence_fmu": ("box", "box_fmu_parameters", "gains"),
    "internal_dynamics_fmu": ("box", "box_fmu_parameters", "gains"),
}

DEFAULT_OUT = Path("reports") / "verification"


def verifier_tag() -> str:
    """Content hash of the code that computes the verdicts: 12 hex digits of SHA-256.

    ``verification/*.py`` and the packages it runs to judge (``mwip_cosim.scenario``,
    ``mwip_cosim.reference``, ``mwip_cosim.master``). A summary carries it; an FMU page embeds a summary
    only when it equals the tag of the verification at hand, so verdicts from an older verifier (a check
    fixed since) are never embedded.

    Returns
    -------
    str
        The tag.
    """
    import mwip_cosim

    here = Path(__file__).resolve().parent
    top = Path(mwip_cosim.__file__).resolve().parent
    digest = hashlib.sha256()
    for root, name in ((here, "verification"), *((top / p, p) for p in ("scenario", "reference", "master"))):
        for path in sorted(root.glob("*.py")):
            digest.update(f"{name}/{path.name}".encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:12]


#: The claims whose results another claim's check takes: its certificate (observer_convergence takes
#: observer_lmi's), its ultimate bound (assumption1_paper_scenario takes observer_convergence's).
PREREQUISITES: dict[str, tuple[str, ...]] = {
    "observer_convergence": ("observer_lmi",),
    "assumption1_paper_scenario": ("observer_convergence",),
}


def needed_claims(claims: Sequence[str] | None = None) -> set[str]:
    """The claims to check for ``claims`` (default all): them and, transitively, their :data:`PREREQUISITES`.

    Parameters
    ----------
    claims : sequence of str, optional
        Claim ids of :data:`CLAIM_IDS`.

    Returns
    -------
    set of str
        The ids to check.

    Raises
    ------
    ValueError
        For an id that is no claim.
    """
    if claims is None:
        return set(CLAIM_IDS)
    unknown = [c for c in claims if c not in CLAIM_IDS]
    if unknown:
        raise ValueError(f"no claim {', '.join(map(repr, unknown))}; the claims are {', '.join(CLAIM_IDS)}")
    needed, todo = set(), list(claims)
    while todo:
        claim = todo.pop()
        if claim not in needed:
            needed.add(claim)
            todo.extend(PREREQUISITES.get(claim, ()))
    return needed


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("mwip-cosim", "numpy", "scipy", "hypothesis", "cvxpy", "clarabel", "sympy", "fmpy", "pythonfmu"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def verify(
    out: str | Path = DEFAULT_OUT,
    profile: str | None = None,
    seed: int = 20141,
    box: UncertaintyBox | None = None,
    fmus_dir: str | Path = "build/fmus",
    user_X: list[tuple[float, float, float, float]] | None = None,
    progress: Callable[[str], None] | None = None,
    mutants: bool = False,
    keep_going: bool = False,
    workers: int | None = None,
    variant: Variant | Mapping[str, object] | None = None,
    claims: Sequence[str] | None = None,
) -> dict:
    """Check the claims of :data:`CLAIM_IDS` and write ``summary.json``, ``report.md``, ``report.html``, JUnit XML.

    Parameters
    ----------
    out : str or pathlib.Path, optional
        Output directory (default ``reports/verification``).
    profile : str, optional
        ``"quick"``, ``"ci"`` or ``"thorough"``; default ``$MWIP_VERIFY_PROFILE`` or ``ci``.
    seed : int, optional
        Seed of hypothesis and of the random simulations.
    box : UncertaintyBox, optional
        Body-parameter box; default nominal to true, widened by 20 %.
    fmus_dir : str or pathlib.Path, optional
        FMU directory for the co-simulated scenario (built there if missing or stale).
    user_X : list of tuple of float, optional
        Extra observer gains to certify.
    progress : callable, optional
        Receives a line as each claim starts.
    mutants : bool, optional
        Then also run the mutation testing of :mod:`verification.mutants` (profile ``quick``, the same
        seed) and store its table under ``mutations``.
    keep_going : bool, optional
        A check that raises gives an ``inconclusive`` verdict, with the exception as its reason, instead
        of stopping the run (the figures are then left out). The mutation run uses it, so that one check
        broken by a planted defect does not hide the verdicts of the others.
    workers : int, optional
        Co-simulate the box samples of :mod:`verification.fmu_box` on a dask ``LocalCluster`` of this many
        workers (the ``sweep`` extra); default in this process, one after the other.
    variant : Variant or mapping, optional
        FMU parameters other than the start values, ``{"controller.gamma": 5.0}`` (``verify --set``):
        every check that depends on one of them (:data:`CLAIM_INPUTS`) runs with it. The summary records
        it under ``variant``, and each claim's parameters under ``dependencies``. The mutation run stays
        on the start values.
    claims : sequence of str, optional
        Check only these claims of :data:`CLAIM_IDS`, and those whose results they take
        (:data:`PREREQUISITES`); the summary lists the claims checked, and leaves out the figures.

    Returns
    -------
    dict
        The summary written to ``summary.json``.

    Raises
    ------
    ValueError
        For a variant the FMUs would refuse (:meth:`Variant.parse`).
    """
    from mwip_cosim.build import ensure_fmus, source_tag
    from mwip_cosim.scenario import simulate_closed_loop

    from .report import as_json, write_reports

    prof = select_profile(profile)
    selected = needed_claims(claims)
    if variant is None or not isinstance(variant, Variant):
        variant = Variant.parse(variant, box)
    elif box is not None:
        variant = Variant(variant.changes, box)
    box = variant.box
    say = progress or (lambda line: None)
    checked: list[Claim] = []
    timing: dict[str, float] = {}
    figures: dict = {}
    dependencies: dict[str, list[str]] = {}

    command = reproduce_command(prof.name, seed, box, user_X, variant)

    raised: list[str] = []

    def timed(name: str, fn: Callable[[VariantView], Claim]) -> Claim | None:
        if name not in selected:
            return None
        say(f"checking {name} ...")
        start = time.perf_counter()
        # The check sees only the inputs it declares (CLAIM_INPUTS): the dependency table is what it reads.
        view = variant.view(CLAIM_INPUTS[name])
        dependencies[name] = variant.depends_on(CLAIM_INPUTS[name])
        try:
            claim = fn(view)
        except Exception as exc:
            if not keep_going:
                raise
            raised.append(name)
            claim = Claim(
                id=name,
                statement="(the check raised before giving a verdict)",
                equation="",
                verdict=INCONCLUSIVE,
                domain="none",
                examples=0,
                evidence={"raised": f"{type(exc).__name__}: {exc}"},
                reason=f"the check raised {type(exc).__name__}: {exc}",
            )
        timing[name] = time.perf_counter() - start
        claim.reproduce = command
        checked.append(claim)
        return claim

    timed("A_positive", lambda v: claim_a_positive(v.box, prof, seed, v.nominal))
    timed("Q_positive", lambda v: claim_q_positive(v.box, prof, seed + 10, v.nominal, v.plant))
    timed(
        "lyapunov_decrease",
        lambda v: claim_lyapunov_decrease(v.box, prof, seed + 20, v.gains, nominal=v.nominal, plant=v.plant),
    )
    timed("surface_dynamics_eq29", lambda v: claim_surface_dynamics_eq29())
    lmi_result: dict = {}

    def lmi(v: VariantView) -> Claim:
        claim, cert, curve = claim_observer_lmi(user_X, rate_curve=prof.figures, X=v.X, nominal=v.nominal)
        lmi_result.update(cert=cert, curve=curve)
        return claim

    timed("observer_lmi", lmi)
    paper_runs: list = []

    def paper(v: VariantView):
        # The paper's scenario in continuous time, once, from the inputs of the claim that asks first.
        if not paper_runs:
            say("simulating the paper's scenario in continuous time ...")
            scenario = Scenario(PAPER.stop_time, PAPER.step, v.x0, v.disturbance, plant=v.plant, nominal=v.nominal)
            paper_runs.append(paper_run(scenario=scenario, gains=v.gains))
        return paper_runs[0]

    timed(
        "observer_convergence",
        lambda v: claim_observer_convergence(lmi_result["cert"], prof, seed, paper(v), v.gains, v.nominal),
    )
    cases: list[dict] = []

    def reaching(v: VariantView) -> Claim:
        cases.extend(reaching_cases(v.gains, v.plant, v.nominal, v.x0, v.disturbance))
        return claim_reaching_time(cases, v.gains, v.nominal)

    timed("reaching_time", reaching)
    timed(
        "finite_time_convergence",
        lambda v: claim_finite_time_convergence(
            paper(v),
            v.gains,
            sgn_evidence=sgn_surface_evidence(v.gains, nominal=v.nominal, x0=v.x0, max_substep=v.max_substep),
            nominal=v.nominal,
            x0=v.x0,
        ),
    )

    def internal(v: VariantView) -> Claim:
        horizon = wheel_horizon(v.plant, prof.internal_horizon)
        scenario = Scenario(horizon, PAPER.step, v.x0, v.disturbance, plant=v.plant, nominal=v.nominal)
        runs = [
            inprocess_run(horizon, d, scenario=scenario, gains=v.gains, max_substep=v.max_substep)
            for d in (v.disturbance, (0.0, 2.0, 0.0))
        ]
        return claim_internal_dynamics(*runs, plant=v.plant, gains=v.gains)

    timed("internal_dynamics", internal)
    cosim: dict = {}

    def assumption1(v: VariantView) -> Claim:
        fmus = ensure_fmus(fmus_dir, quiet=True)
        result = simulate_closed_loop(
            fmus, "tsmc-ndo", stop_time=PAPER.stop_time, step=PAPER.step, parameters=v.fmu_parameters
        )
        if not result.completed:
            raise RuntimeError(f"the paper's co-simulation failed: {result.message}")
        columns = {name: result[name] for name in result.names}
        _, tilde = sampled_disturbance(result["time"], columns, v.plant, v.nominal, v.disturbance)
        cosim.update(t=result["time"], tilde=tilde, S=result["controller.S"])
        claim = claim_assumption1_paper_scenario(result["time"], tilde, result["plant.theta_b"], v.gains)
        # What the observer's ultimate bound (observer_convergence) predicted for this measurement.
        observer = next(c for c in checked if c.id == "observer_convergence")
        claim.evidence["observer_ultimate_bound"] = observer.evidence.get("ultimate_bound_and_assumption1")
        return claim

    timed("assumption1_paper_scenario", assumption1)
    box_records: list[dict] = []

    def box_run(v: VariantView) -> list[dict]:
        if not box_records:
            say(f"co-simulating {prof.box_samples} Sobol samples of the box through the FMUs ...")
            fmus = ensure_fmus(fmus_dir, quiet=True)
            box_records.extend(
                run_box(fmus, v.box, prof, seed, workers=workers, gains=v.gains, base=v.box_fmu_parameters)
            )
        return box_records

    timed("lyapunov_decrease_fmu", lambda v: claim_lyapunov_decrease_fmu(box_run(v)))
    timed("reaching_time_fmu", lambda v: claim_reaching_time_fmu(box_run(v)))
    timed("ultimate_boundedness_fmu", lambda v: claim_ultimate_boundedness_fmu(box_run(v), v.gains))
    timed("balance_box", lambda v: claim_balance_box(box_run(v)))
    timed("observer_convergence_fmu", lambda v: claim_observer_convergence_fmu(box_run(v)))
    timed("internal_dynamics_fmu", lambda v: claim_internal_dynamics_fmu(box_run(v), v.gains))
    assert [c.id for c in checked] == [c for c in CLAIM_IDS if c in selected]
    if prof.figures and not raised and paper_runs and len(checked) == len(CLAIM_IDS):
        figures.update(
            paper=paper_runs[0], cosim=cosim, cases=cases, lmi_curve=lmi_result["curve"], gains=variant.gains
        )
        box_claims = [c.to_dict() for c in checked if "per_sample" in c.evidence]
        figures.update(box_claims=box_claims, box_records=box_records)
    summary = {
        "claims": [c.to_dict() for c in checked],
        "profile": prof.name,
        "seed": seed,
        "box": box.as_dict(),
        # The parameters changed with --set (none: the FMUs' start values, the paper's setting), and which
        # FMU parameters each claim's verdict is computed from.
        "variant": variant.as_dict(),
        "dependencies": dependencies,
        "versions": _versions(),
        # The hash of the model sources the verdicts were computed from (the FMUs' tag when built from them):
        # an FMU embeds these verdicts only when its own tag is this one.
        "source_tag": source_tag(),
        # ... and of the verification code that computed them: both must match for an FMU to embed them.
        "verifier_tag": verifier_tag(),
        "wall_time_s": {k: round(v, 3) for k, v in timing.items()},
    }
    if keep_going:
        summary["raised"] = raised
    if mutants:
        from .mutants import mutation_run

        say("mutation testing: the baseline and every mutant, two at a time ...")
        summary["mutations"] = mutation_run(seed=seed, progress=say)
    summary = as_json(summary)
    write_reports(Path(out), summary, figures)
    return summary


def reproduce_command(
    profile: str,
    seed: int,
    box: UncertaintyBox,
    user_X: list[tuple[float, float, float, float]] | None = None,
    variant: Variant | None = None,
) -> str:
    """The ``mwip-cosim verify`` command that gives the same verdicts: profile, seed, box, gains, variant.

    Parameters
    ----------
    profile : str
        The profile's name.
    seed : int
        The seed.
    box : UncertaintyBox
        The body-parameter box (stated where it is not the default one around the variant's bodies).
    user_X : list of tuple of float, optional
        The extra observer gains certified.
    variant : Variant, optional
        The parameters changed (``--set``).

    Returns
    -------
    str
        The command line.
    """
    parts = ["mwip-cosim verify", f"--profile {profile}", f"--seed {seed}"]
    variant = variant or Variant()
    if box != UncertaintyBox.default(nominal=variant.nominal, true=variant.plant):
        parts.append("--box " + ",".join(f"{k}={lo!r}:{hi!r}" for k, (lo, hi) in box.as_dict().items()))
    parts += [f"--X {','.join(repr(float(x)) for x in X)}" for X in user_X or ()]
    parts += variant.set_arguments() if variant is not None else []
    return " ".join(parts)


def verdict_table(summary: dict) -> str:
    """The verdict table as aligned text, for the CI log.

    Parameters
    ----------
    summary : dict
        From :func:`verify`, or its ``summary.json`` read back.

    Returns
    -------
    str
        One line per claim.
    """
    rows = [("claim", "verdict", "examples", "equation")]
    rows += [(c["id"], c["verdict"], str(c["examples"]), c["equation"]) for c in summary["claims"]]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join(f"{r[0]:<{widths[0]}}  {r[1]:<{widths[1]}}  {r[2]:>{widths[2]}}  {r[3]}" for r in rows)


__all__ = [
    "CLAIM_IDS",
    "CLAIM_INPUTS",
    "DEFAULT_OUT",
    "PREREQUISITES",
    "needed_claims",
    "reproduce_command",
    "verdict_table",
    "verifier_tag",
    "verify",
]
