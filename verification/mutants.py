"""Mutation testing of the verification: planted defects in the code the FMUs run must move a verdict.

A :class:`Mutant` replaces one exact source snippet of :mod:`mwip.core` by a defective one. Each mutant
is applied to a temporary copy of the ``mwip`` package's source tree (the repository's own files are
never touched), and the whole verification runs in a subprocess with that copy first on
``PYTHONPATH``: the in-process claims import the mutated :mod:`mwip.core`, and the FMUs are built from
it too (:func:`mwip_cosim.build.source_dir` follows ``mwip.__file__``). Each claim's verdict is compared
with that of an unmutated baseline run with the same profile and seed; a mutant *kills* a claim whose
verdict it changes. The runs use ``verify --keep-going``: a check that raises on the defect gives an
``inconclusive`` verdict (a kill, listed apart as ``killed_by_crash``) and the other checks still run. A
run that crashes as a whole or times out kills every claim, flagged ``crashed``; such kills do not count
towards :func:`claims_not_killed`, so one crash cannot hide a claim that no verdict change reaches.

A claim that no mutant kills is a finding about the verification: its check does not depend on any
of these defects.

Kills differ in strength (:func:`kill_kinds`): a verdict moved to ``fails`` says the check saw the defect
and judged it; one moved only to ``inconclusive`` says a premise of the check failed (the loop fell, the
layer was not reached), or the check raised, or the run crashed. The table records the kind of every
kill, and lists the mutants that no kill to ``fails`` catches (:func:`mutants_without_fails`).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from mwip_cosim.build.accelerate import ENVIRONMENT as ACCELERATE_ENVIRONMENT

#: Default profile of the mutation run: fewer examples than ``ci``, so that it fits in minutes.
MUTATION_PROFILE = "quick"

#: Wall-clock limit of one verification subprocess [s]; a run past it counts as a crash.
DEFAULT_TIMEOUT = 900.0


class MutantNotApplicableError(RuntimeError):
    """A mutant's snippet is not found exactly once: the core changed and the mutant must be updated."""


@dataclass(frozen=True)
class Mutant:
    """One planted defect: an exact snippet of a core file and its replacement.

    Attributes
    ----------
    id : str
        Stable identifier.
    description : str
        The defect, in words.
    file : str
        Path under ``mwip/core/``, e.g. ``"control.py"``.
    snippet : str
        The exact source text replaced; it must occur exactly once in the file.
    replacement : str
        The defective text.
    """

    id: str
    description: str
    file: str
    snippet: str
    replacement: str

    def count(self, package: Path) -> int:
        """How often :attr:`snippet` occurs in the mutant's file.

        Parameters
        ----------
        package : pathlib.Path
            The ``mwip`` package directory.

        Returns
        -------
        int
            Occurrences (1 for an applicable mutant).
        """
        return (package / "core" / self.file).read_text(encoding="utf-8").count(self.snippet)

    def apply(self, package: Path) -> None:
        """Replace the snippet in a copy of the package, in place.

        Parameters
        ----------
        package : pathlib.Path
            The ``mwip`` package directory of a temporary copy.

        Raises
        ------
        MutantNotApplicableError
            When the snippet does not occur exactly once: a refactor of the core must never disable a
            mutant silently.
        """
        path = package / "core" / self.file
        text = path.read_text(encoding="utf-8")
        n = text.count(self.snippet)
        if n != 1:
            raise MutantNotApplicableError(
                f"mutant {self.id}: snippet found {n} times in core/{self.file}, expected once"
            )
        path.write_text(text.replace(self.snippet, self.replacement), encoding="utf-8")


#: The planted defects, each a plausible slip in the code the FMUs run.
MUTANTS: tuple[Mutant, ...] = (
    Mutant(
        "observer_sign",
        "observer: sign of the correction term flipped, L = -X M^-1 (eq. 14)",
        "observer.py",
        "    return _matmul(X, inverse_mass_matrix(k_hat, cos_b))",
        "    return tuple(-x for x in _matmul(X, inverse_mass_matrix(k_hat, cos_b)))",
    ),
    Mutant(
        "slow_observer",
        "observer: gain X scaled by 1e-3 (observer about 1000 times slower)",
        "params.py",
        "        return (self.c1, self.c2, self.c3, self.c4)",
        "        return (1e-3 * self.c1, 1e-3 * self.c2, 1e-3 * self.c3, 1e-3 * self.c4)",
    ),
    Mutant(
        "gamma_negated",
        "law: switching gain k = -gamma + m11 d2 + |D2| d1 (gamma <= 0 in eq. 26)",
        "control.py",
        "    return gamma + m11_hat * d2 + abs(D2) * d1",
        "    return -gamma + m11_hat * d2 + abs(D2) * d1",
    ),
    Mutant(
        "dropped_tau_d2",
        "law: the term m11^ tau_d2^ dropped from eq. (25)",
        "control.py",
        "    numerator = f + k_hat.m11 * tau_d_hat[1] - D2 * tau_d_hat[0]",
        "    numerator = f - D2 * tau_d_hat[0]",
    ),
    Mutant(
        "mass_matrix_m21",
        "model: M21 = m11 + 0.5 m12 cos(theta_b) in eq. (4), shared by plant, observer and law",
        "model.py",
        "    return (k.m11, m12c, k.m11 + m12c, k.m22 + m12c)",
        "    return (k.m11, m12c, k.m11 + 0.5 * m12c, k.m22 + m12c)",
    ),
    Mutant(
        "det_wrong_entry",
        "model: A = det M = m11 M22 - M12 M22 (M22 for M21) in eq. (17), as the parameter validation uses it",
        "model.py",
        "    return m11 * m22 - m12 * m21",
        "    return m11 * m22 - m12 * m22",
    ),
    Mutant(
        "sat_width",
        "law: boundary layer sat(S / (10 phi)) instead of sat(S / phi) (eq. 34)",
        "surface.py",
        "        return sat(S / phi)",
        "        return sat(S / (10.0 * phi))",
    ),
    Mutant(
        "surface_c_sign",
        "surface: S = omega_b - c theta_b - v' + c v, sign of c flipped in eq. (23)",
        "surface.py",
        "    return omega_b + c * theta_b - v_dot - c * v",
        "    return omega_b - c * theta_b - v_dot + c * v",
    ),
)


def package_dir() -> Path:
    """The ``mwip`` package directory the verification imports (the one the FMUs bundle).

    Returns
    -------
    pathlib.Path
        ``.../fmu_src/mwip``.
    """
    from mwip_cosim.build import source_dir

    return source_dir()


def prepare(workdir: Path, mutant: Mutant | None) -> Path:
    """Copy the ``mwip`` source tree into ``workdir`` and apply ``mutant`` to the copy.

    Parameters
    ----------
    workdir : pathlib.Path
        An empty temporary directory.
    mutant : Mutant or None
        The defect; None leaves the copy as it is (the baseline).

    Returns
    -------
    pathlib.Path
        The directory to put first on ``PYTHONPATH`` (it holds the ``mwip`` package).
    """
    root = workdir / "fmu_src"
    # Byte-code caches are left behind: a stale .pyc of the original must never be imported instead.
    shutil.copytree(package_dir(), root / "mwip", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    if mutant is not None:
        mutant.apply(root / "mwip")
    return root


def _environment(src: Path) -> dict[str, str]:
    """The subprocess's environment: ``src`` (the mutated copy) first on ``PYTHONPATH``.

    Parameters
    ----------
    src : pathlib.Path
        The directory holding the copied ``mwip`` package.

    Returns
    -------
    dict
        The environment.
    """
    import verification

    env = dict(os.environ)
    # The mutated copy first, so that it shadows the editable install of mwip; the project root after it,
    # so that the verification package is found from the temporary working directory.
    project = Path(verification.__file__).resolve().parent.parent
    parts = [str(src), str(project), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in parts if p)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.pop("MWIP_VERIFY_PROFILE", None)
    # The baseline's and the mutants' FMUs bundle the sources uncompiled: the compiled core is the
    # same sources compiled (tests/test_accelerate.py shows the two bit-identical), and compiling
    # the FMUs of every mutant would cost about 15 s each.
    env[ACCELERATE_ENVIRONMENT] = "0"
    return env


def run_one(
    mutant: Mutant | None,
    profile: str,
    seed: int,
    workdir: Path,
    timeout: float = DEFAULT_TIMEOUT,
    claims: Sequence[str] | None = None,
) -> dict:
    """Run the whole verification on a (mutated) copy of the core, in a subprocess.

    Parameters
    ----------
    mutant : Mutant or None
        The defect; None for the baseline.
    profile : str
        Verification profile.
    seed : int
        Seed of hypothesis and of the random simulations.
    workdir : pathlib.Path
        Empty directory for the copy, its FMUs (``fmus/``) and its report (``v/``).
    timeout : float, optional
        Wall-clock limit [s]; past it the run is killed and counts as a crash.
    claims : sequence of str, optional
        Check only these claims (``verify --claims``); default all.

    Returns
    -------
    dict
        ``id`` (``"baseline"`` for None), ``claims`` (those asked for; None: all), ``verdicts`` (claim id to
        verdict; empty after a crash),
        ``raised`` (the claims whose check raised, hence inconclusive), ``crashed`` (bool: the whole run
        failed), ``error`` (the tail of stderr, or why it crashed) and ``seconds``.
    """
    start = time.perf_counter()
    name = mutant.id if mutant is not None else "baseline"
    src = prepare(workdir, mutant)
    out = workdir / "v"
    command = [
        sys.executable,
        "-m",
        "mwip_cosim.cli",
        "verify",
        "--profile",
        profile,
        "--seed",
        str(seed),
        "--fmus",
        str(workdir / "fmus"),
        "--out",
        str(out),
        "--quiet",
        # One check broken by the defect gives an inconclusive verdict instead of hiding all the others.
        "--keep-going",
    ]
    if claims is not None:
        command += ["--claims", ",".join(claims)]
    error = ""
    try:
        done = subprocess.run(
            command, cwd=workdir, env=_environment(src), capture_output=True, text=True, timeout=timeout, check=False
        )
        if done.returncode != 0:
            error = f"exit code {done.returncode}: " + done.stderr.strip()[-2000:]
    except subprocess.TimeoutExpired:
        error = f"timed out after {timeout:g} s"
    verdicts: dict[str, str] = {}
    raised: list[str] = []
    if not error:
        try:
            summary = json.loads((out / "summary.json").read_text())
            verdicts = {c["id"]: c["verdict"] for c in summary["claims"]}
            raised = list(summary.get("raised", []))
        except (OSError, ValueError, KeyError) as exc:
            error = f"no readable summary.json: {exc}"
    return {
        "id": name,
        "claims": list(claims) if claims is not None else None,
        "verdicts": verdicts,
        "raised": raised,
        "crashed": bool(error),
        "error": error,
        "seconds": round(time.perf_counter() - start, 1),
    }


def claims_not_killed(baseline: dict[str, str], runs: Iterable[dict]) -> list[str]:
    """The claims whose verdict no mutant changed (runs that crashed as a whole do not count).

    Parameters
    ----------
    baseline : dict
        Claim id to verdict of the unmutated run.
    runs : iterable of dict
        Mutant results of :func:`run_one`.

    Returns
    -------
    list of str
        Claim ids, in the baseline's order.
    """
    moved = {claim for run in runs if not run["crashed"] for claim in killed(baseline, run)}
    return [claim for claim in baseline if claim not in moved]


def killed(baseline: dict[str, str], run: dict) -> list[str]:
    """The claims a mutant kills among those its run checked: all after a crash, else those whose verdict differs.

    Parameters
    ----------
    baseline : dict
        Claim id to verdict of the unmutated run.
    run : dict
        A result of :func:`run_one`.

    Returns
    -------
    list of str
        Claim ids, in the baseline's order.
    """
    asked = [c for c in baseline if run.get("claims") is None or c in run["claims"]]
    if run["crashed"]:
        return asked
    return [claim for claim in asked if run["verdicts"].get(claim) != baseline[claim]]


def kill_kinds(baseline: dict[str, str], run: dict) -> dict[str, str]:
    """The kind of each of a mutant's kills (:func:`killed`): what its verdict moved to.

    Parameters
    ----------
    baseline : dict
        Claim id to verdict of the unmutated run.
    run : dict
        A result of :func:`run_one`.

    Returns
    -------
    dict of str to str
        Claim id to ``"crashed"`` (the whole run failed), ``"raised"`` (the check raised: inconclusive),
        or the mutant's verdict (``"fails"``, ``"inconclusive"``, ``"holds-on-domain"``, ...), in the
        baseline's order.
    """
    kinds = {}
    for claim in killed(baseline, run):
        if run["crashed"]:
            kinds[claim] = "crashed"
        elif claim in run["raised"]:
            kinds[claim] = "raised"
        else:
            kinds[claim] = run["verdicts"][claim]
    return kinds


def mutants_without_fails(mutants: Iterable[dict]) -> list[str]:
    """The mutants of a table that no kill to ``fails`` catches (their kills are all weaker, or none).

    Parameters
    ----------
    mutants : iterable of dict
        ``mutation_run(...)["mutants"]``.

    Returns
    -------
    list of str
        Mutant ids, in the table's order.
    """
    return [m["id"] for m in mutants if "fails" not in m["kill_kinds"].values()]


def mutation_run(
    profile: str = MUTATION_PROFILE,
    seed: int = 20141,
    mutants: Iterable[Mutant] = MUTANTS,
    jobs: int = 2,
    timeout: float = DEFAULT_TIMEOUT,
    progress: Callable[[str], None] | None = None,
    greedy: bool = False,
) -> dict:
    """Run the baseline and every mutant, at most ``jobs`` at a time, and tabulate the kills.

    Parameters
    ----------
    profile : str, optional
        Verification profile of every run (default ``quick``).
    seed : int, optional
        The same seed for every run, so that only the mutation differs.
    mutants : iterable of Mutant, optional
        The defects (default :data:`MUTANTS`).
    jobs : int, optional
        Verification subprocesses at a time.
    timeout : float, optional
        Wall-clock limit of one run [s].
    progress : callable, optional
        Receives a line as each run ends.
    greedy : bool, optional
        Check, in each mutant's run, only the claims that no finished mutant has killed yet by a changed
        verdict (a kill by a raised check or a crash does not count there): what is needed to know
        ``claims_not_killed`` and ``claims_killed_only_by_crash``, in far less time. The table then holds
        each mutant's kills among the claims it checked (``claims``); without it, every run checks all.

    Returns
    -------
    dict
        ``profile``, ``seed``, ``baseline`` (claim id to verdict), ``mutants`` (one per mutant: ``id``,
        ``description``, ``file``, ``killed`` (claim ids), ``kill_kinds`` (claim id to kind,
        :func:`kill_kinds`), ``killed_by_crash`` (those of them whose check raised, or all after a crash),
        ``crashed`` (the whole run failed), ``verdicts``, ``error``, ``seconds``), ``claims_not_killed``,
        ``claims_killed_only_by_crash``, ``mutants_without_fails`` (:func:`mutants_without_fails`; in a
        greedy run a mutant is asked only the claims left to kill, so it may have met no check that
        could fail) and ``wall_time_s``.

    Raises
    ------
    MutantNotApplicableError
        Before any run, when a mutant's snippet is not found exactly once.
    RuntimeError
        When the baseline itself does not complete (then no comparison means anything).
    """
    mutants = list(mutants)
    package = package_dir()
    for m in mutants:
        if m.count(package) != 1:
            raise MutantNotApplicableError(f"mutant {m.id}: snippet found {m.count(package)} times in core/{m.file}")
    say = progress or (lambda line: None)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mwip-mutants-") as tmp:
        root = Path(tmp)

        lock = threading.Lock()
        finished: list[tuple[Mutant | None, dict]] = []

        def remaining() -> list[str] | None:
            """The claims still to kill, once the baseline is known (greedy only); None: all."""
            with lock:
                base = next((r for m, r in finished if m is None and not r["crashed"]), None)
                if not greedy or base is None:
                    return None
                clean = {
                    claim
                    for m, r in finished
                    if m is not None and not r["crashed"]
                    for claim in killed(base["verdicts"], r)
                    if claim not in r["raised"]
                }
                return [c for c in base["verdicts"] if c not in clean]

        def job(i: int, mutant: Mutant | None) -> dict:
            workdir = root / f"{i:02d}"
            workdir.mkdir()
            claims = remaining() if mutant is not None else None
            if claims == []:  # every claim is killed already
                result = {"id": mutant.id, "claims": [], "verdicts": {}, "raised": [], "crashed": False}
                result.update(error="", seconds=0.0)
            else:
                result = run_one(mutant, profile, seed, workdir, timeout, claims)
            with lock:
                finished.append((mutant, result))
            say(f"mutant {result['id']}: {'crashed' if result['crashed'] else 'done'} in {result['seconds']:g} s")
            return result

        # Threads suffice: each only waits on its verification subprocess.
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            futures = [pool.submit(job, i, m) for i, m in enumerate([None, *mutants])]
            results = [f.result() for f in futures]
    base, runs = results[0], results[1:]
    if base["crashed"]:
        raise RuntimeError(f"the unmutated baseline run failed: {base['error']}")
    baseline = base["verdicts"]
    table = {
        "profile": profile,
        "seed": seed,
        "baseline": baseline,
        "mutants": [
            {
                "id": m.id,
                "description": m.description,
                "file": f"mwip/core/{m.file}",
                "killed": killed(baseline, run),
                "kill_kinds": kill_kinds(baseline, run),
                "killed_by_crash": [c for c, k in kill_kinds(baseline, run).items() if k in ("raised", "crashed")],
                "crashed": run["crashed"],
                "claims": run["claims"],
                "verdicts": run["verdicts"],
                "error": run["error"],
                "seconds": run["seconds"],
            }
            for m, run in zip(mutants, runs, strict=True)
        ],
        "claims_not_killed": claims_not_killed(baseline, runs),
        "claims_killed_only_by_crash": [
            c
            for c in baseline
            if c not in claims_not_killed(baseline, runs)
            and all(c not in killed(baseline, r) or c in r["raised"] for r in runs if not r["crashed"])
        ],
        "wall_time_s": round(time.perf_counter() - start, 1),
    }
    table["mutants_without_fails"] = mutants_without_fails(table["mutants"])
    return table


def markdown_table(mutations: dict) -> list[str]:
    """The mutation table as Markdown lines: one row per mutant, one column per claim.

    Parameters
    ----------
    mutations : dict
        ``summary["mutations"]``, as :func:`mutation_run` returns it.

    Returns
    -------
    list of str
        Lines: the claims no mutant killed first (a finding about the verification), then the table,
        whose cells give the mutant's verdict, in bold with "killed" where it differs from the baseline.
    """
    claims = list(mutations["baseline"])
    lines = [
        "## Mutation testing",
        "",
        f"Planted defects in `mwip.core` (the code the FMUs run); profile `{mutations['profile']}`, "
        f"seed {mutations['seed']}, {mutations['wall_time_s']:g} s. A mutant kills a claim whose verdict "
        "differs from the unmutated baseline's; a crashed run kills every claim but does not count below.",
        "",
    ]
    missed = mutations["claims_not_killed"]
    if missed:
        lines += [
            "**Claims no mutant killed** (their check does not see any planted defect): "
            + ", ".join(f"`{c}`" for c in missed),
            "",
        ]
    else:
        lines += ["Every claim is killed by at least one mutant.", ""]
    weak = mutations.get("mutants_without_fails")
    if weak:
        lines += [
            "**Mutants no kill to *fails* catches** (each moved verdicts only to *inconclusive*, or a check "
            "raised, or it met no check that could fail): " + ", ".join(f"`{m}`" for m in weak),
            "",
        ]
    elif weak == []:
        lines += ["Every mutant is caught by at least one kill to *fails*.", ""]
    if mutations["claims_killed_only_by_crash"]:
        lines += [
            "Killed only where the check raised (no clean verdict change): "
            + ", ".join(f"`{c}`" for c in mutations["claims_killed_only_by_crash"]),
            "",
        ]
    lines += [
        "| mutant | defect | " + " | ".join(f"`{c}`" for c in claims) + " |",
        "|---|---|" + "---|" * len(claims),
        "| baseline | none | " + " | ".join(mutations["baseline"][c] for c in claims) + " |",
    ]
    for m in mutations["mutants"]:
        if m["crashed"]:
            cells = ["**crashed**"] * len(claims)
        else:
            cells = [
                ("**killed: check raised**" if c in m["killed_by_crash"] else f"**killed: {m['verdicts'][c]}**")
                if c in m["killed"]
                else m["verdicts"].get(c, "not checked")  # a greedy run checks only the claims left to kill
                for c in claims
            ]
        # A "|" inside a cell (|D2|) would split it: escaped.
        lines.append(f"| {m['id']} | {m['description'].replace('|', '&#124;')} | " + " | ".join(cells) + " |")
    lines.append("")
    for m in mutations["mutants"]:
        if m["crashed"]:
            lines += [f"`{m['id']}` crashed: `{m['error'][-300:]}`", ""]
        elif m["killed_by_crash"]:
            lines += [f"`{m['id']}`: the check of {', '.join(f'`{c}`' for c in m['killed_by_crash'])} raised", ""]
    return lines


__all__ = [
    "DEFAULT_TIMEOUT",
    "MUTANTS",
    "MUTATION_PROFILE",
    "Mutant",
    "MutantNotApplicableError",
    "claims_not_killed",
    "kill_kinds",
    "killed",
    "markdown_table",
    "mutants_without_fails",
    "mutation_run",
    "package_dir",
    "prepare",
    "run_one",
]
