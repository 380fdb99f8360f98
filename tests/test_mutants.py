"""Mutation testing of the verification (verification/mutants.py): every claim must see a planted defect."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from verification.mutants import (
    MUTANTS,
    MutantNotApplicableError,
    kill_kinds,
    killed,
    markdown_table,
    mutants_without_fails,
    mutation_run,
    package_dir,
    prepare,
)
from verification.mutants import _environment as mutant_environment
from verification.runner import CLAIM_IDS

#: Claims that no defect in the code the FMUs run can move, each with the reason.
UNKILLABLE: dict[str, str] = {
    # Its verdict is already "fails", and the worst sample is t = 0, where the estimate starts at zero by
    # design and the paper's own tau_ex(0) = 100 N.m gives |tau_tilde_1| of about 105 against d1 = 1: a
    # defect can only make the observer worse, never bring that sample under d1. A defect that makes the
    # loop fall later does not move it either: the samples before the fall, t = 0 among them, are judged.
    "assumption1_paper_scenario": "fails at t = 0 for every observer: tau_d_hat(0) = 0, tau_d(0) ~ 105 N.m",
}


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m.id for m in MUTANTS])
def test_every_snippet_is_found_exactly_once(mutant):
    """A refactor of the core that loses a snippet must fail here, not disable the mutant silently."""
    assert mutant.count(package_dir()) == 1


def test_mutant_ids_are_unique():
    assert len({m.id for m in MUTANTS}) == len(MUTANTS)


def test_a_missing_snippet_raises(tmp_path):
    src = prepare(tmp_path, None)
    mutant = MUTANTS[0]
    mutant.apply(src / "mwip")
    with pytest.raises(MutantNotApplicableError):
        mutant.apply(src / "mwip")  # the snippet is gone once applied


def test_prepare_mutates_only_the_copy(tmp_path):
    mutant = next(m for m in MUTANTS if m.id == "dropped_tau_d2")
    original = (package_dir() / "core" / mutant.file).read_text()
    src = prepare(tmp_path, mutant)
    copied = (src / "mwip" / "core" / mutant.file).read_text()
    assert mutant.replacement in copied and mutant.snippet not in copied
    assert (package_dir() / "core" / mutant.file).read_text() == original


def _simulate(workdir: Path, mutant) -> dict[str, list[float]]:
    """Build the plant and TSMC-NDO FMUs from a (mutated) copy in a subprocess and co-simulate 1 s."""
    src = prepare(workdir, mutant)
    env = mutant_environment(src)
    fmus, csv_path = workdir / "fmus", workdir / "run.csv"
    cli = [sys.executable, "-m", "mwip_cosim.cli"]
    build = [*cli, "build", "--out", str(fmus), "--model", "MwipPlant", "--model", "TsmcNdoController"]
    subprocess.run(build, cwd=workdir, env=env, check=True, capture_output=True, timeout=600)
    simulate = [*cli, "simulate", "--fmus", str(fmus), "--stop-time", "1", "--output", str(csv_path), "-q"]
    subprocess.run(simulate, cwd=workdir, env=env, check=True, capture_output=True, timeout=600)
    with csv_path.open() as f:
        rows = list(csv.DictReader(f))
    return {name: [float(r[name]) for r in rows] for name in rows[0]}


@pytest.mark.integration
def test_a_mutant_changes_what_the_fmus_do(tmp_path):
    """The FMUs built from a mutated copy see the defect: the torque of the 1 s run differs from the baseline's."""
    base = _simulate(tmp_path / "base", None)
    mutated = _simulate(tmp_path / "mutant", next(m for m in MUTANTS if m.id == "dropped_tau_d2"))
    column = next(name for name in base if name.endswith(".u"))
    assert len(base[column]) == len(mutated[column])
    assert max(abs(a - b) for a, b in zip(base[column], mutated[column], strict=True)) > 1e-3


@pytest.mark.slow
@pytest.mark.integration
def test_every_claim_is_killed_by_some_mutant():
    """The mutation run (profile quick, greedy: each mutant checks the claims no mutant has killed yet by a
    changed verdict): no claim's check is blind to every planted defect."""
    assert os.cpu_count()  # two subprocesses at a time
    result = mutation_run(greedy=True)
    assert list(result["baseline"]) == list(CLAIM_IDS)
    assert not any(m["crashed"] for m in result["mutants"]), [m["error"] for m in result["mutants"]]
    assert result["claims_not_killed"] == sorted(UNKILLABLE, key=CLAIM_IDS.index), result
    assert not result["claims_killed_only_by_crash"], result


def test_a_mutant_kills_only_among_the_claims_its_run_checked():
    """A greedy run's verdicts hold the claims it was asked for: the others are not kills."""
    baseline = {"A_positive": "holds", "observer_lmi": "holds", "balance_box": "holds"}
    run = {"claims": ["balance_box"], "verdicts": {"balance_box": "fails"}, "crashed": False, "raised": []}
    assert killed(baseline, run) == ["balance_box"]
    assert killed(baseline, {**run, "crashed": True, "verdicts": {}}) == ["balance_box"]
    assert killed(baseline, {**run, "claims": None, "verdicts": dict(baseline)}) == []


def test_each_kill_has_its_kind_and_a_table_names_the_mutants_no_fails_catches():
    """A kill to fails, to inconclusive, by a raised check, by a crash: told apart in the table and its summary."""
    baseline = {"balance_box": "holds", "observer_lmi": "holds", "reaching_time": "holds"}
    strong = {"claims": None, "crashed": False, "raised": ["reaching_time"]}
    strong["verdicts"] = {"balance_box": "fails", "observer_lmi": "inconclusive", "reaching_time": "inconclusive"}
    weak = {"claims": None, "crashed": False, "raised": [], "verdicts": {**baseline, "balance_box": "inconclusive"}}
    crashed = {"claims": None, "crashed": True, "raised": [], "verdicts": {}}
    assert kill_kinds(baseline, strong) == {
        "balance_box": "fails",
        "observer_lmi": "inconclusive",
        "reaching_time": "raised",
    }
    assert kill_kinds(baseline, weak) == {"balance_box": "inconclusive"}
    assert kill_kinds(baseline, crashed) == dict.fromkeys(baseline, "crashed")
    assert kill_kinds(baseline, {**weak, "verdicts": dict(baseline)}) == {}
    rows = [
        {
            "id": name,
            "description": name,
            "kill_kinds": kill_kinds(baseline, run),
            "killed": killed(baseline, run),
            "killed_by_crash": [],
            "crashed": run["crashed"],
            "verdicts": run["verdicts"],
            "error": "",
        }
        for name, run in (("strong", strong), ("weak", weak), ("crashed", crashed))
    ]
    assert mutants_without_fails(rows) == ["weak", "crashed"]
    table = {"profile": "quick", "seed": 1, "wall_time_s": 1.0, "baseline": baseline, "mutants": rows}
    table.update(claims_not_killed=[], claims_killed_only_by_crash=[], mutants_without_fails=["weak", "crashed"])
    text = "\n".join(markdown_table(table))
    assert "**Mutants no kill to *fails* catches**" in text and "`weak`, `crashed`" in text, text
    assert "Every mutant is caught" in "\n".join(markdown_table({**table, "mutants_without_fails": []}))
