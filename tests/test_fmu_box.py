"""The closed-loop claims through the FMUs over the box (verification.fmu_box): they hold on the FMUs as
built, fail on FMUs whose law is planted short of what the claims check, and give their Clopper-Pearson bound."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import binom
from tools import require_module

from mwip.core import TRUE
from mwip_cosim.scenario import simulate_closed_loop
from mwip_cosim.scenario.box import UncertaintyBox
from verification.claims import FAILS, HOLDS, INCONCLUSIVE
from verification.fmu_box import (
    HORIZON_B,
    _accelerations,
    _run_balanced,
    box_ranges,
    claim_balance_box,
    claim_internal_dynamics_fmu,
    claim_lyapunov_decrease_fmu,
    claim_observer_convergence_fmu,
    claim_reaching_time_fmu,
    claim_ultimate_boundedness_fmu,
    clopper_pearson_lower,
    evaluate_sample,
    run_box,
    run_parameters,
)
from verification.mutants import MUTANTS, prepare
from verification.mutants import _environment as mutant_environment
from verification.profiles import Profile
from verification.simulation import Run, internal_measures

pytestmark = pytest.mark.integration

TWO = Profile("two", max_examples=1, simulations=1, box_samples=2)
CLAIMS = (
    claim_lyapunov_decrease_fmu,
    claim_reaching_time_fmu,
    claim_ultimate_boundedness_fmu,
    claim_balance_box,
    claim_observer_convergence_fmu,
    claim_internal_dynamics_fmu,
)


@pytest.mark.parametrize(("k", "n"), [(128, 128), (16, 16), (4, 4), (10, 16), (1, 5), (3, 40)])
def test_clopper_pearson_bound_is_where_the_binomial_tail_is_five_percent(k, n):
    """Independent of the beta quantile it is computed with: P(Binomial(n, p) >= k) = 0.05 at the bound."""
    p = clopper_pearson_lower(k, n)
    assert binom.sf(k - 1, n, p) == pytest.approx(0.05, rel=1e-9)
    assert binom.sf(k - 1, n, p * (1 - 1e-6)) < 0.05 < binom.sf(k - 1, n, min(1.0, p * (1 + 1e-6)))


def test_clopper_pearson_all_hold_and_none_hold():
    assert clopper_pearson_lower(128, 128) == pytest.approx(0.05 ** (1 / 128))
    assert f"{clopper_pearson_lower(128, 128):.1%}" == "97.7%"  # the "128 of 128 samples"
    assert clopper_pearson_lower(0, 10) == 0.0
    with pytest.raises(ValueError):
        clopper_pearson_lower(3, 2)


@pytest.fixture(scope="module")
def records(fmus):
    return run_box(fmus, UncertaintyBox.default(), TWO, seed=20141)


def test_the_fmu_claims_hold_on_the_fmus_as_built(records):
    for claim in (fn(records) for fn in CLAIMS):
        assert claim.verdict == HOLDS, (claim.id, claim.domain, claim.reason)
        assert claim.evidence["box_share"] == {
            "holds": 2,
            "applicable": 2,
            "share_lower_bound": clopper_pearson_lower(2, 2),
            "confidence": 0.95,
        }
        assert "2 of 2 Sobol samples" in claim.domain
        assert claim.evidence["per_sample"] == [HOLDS, HOLDS]
    a = [r["A"] for r in records]
    # Run A starts outside the layer (v off), steps there while Assumption 1 holds, and reaches the layer
    # no later than eq. (29)'s envelope, which it follows closely.
    assert all(x["starts_outside_layer"] and x["samples_outside_layer_assumption1"] > 1000 for x in a)
    assert all(0.95 < x["ratio_to_envelope"] <= 1.0 for x in a)
    assert all(x["paper_bound_applicable"] and x["ratio_to_global_bound"] < 0.2 for x in a)
    # Measured against the equations of verification.symbolic: eq. (29) to rounding, the FMUs' S to the
    # trapezoid rule's third-order error (2e-5 of a step's change where the body starts at 0.9 rad/s).
    assert all(x["max_rel_Sdot_vs_eq29"] < 1e-11 for x in a)
    assert all(x["max_rel_step_vs_trapezoid_of_plant_Sdot"] < 1e-4 for x in a)
    # The samples start the body moving (omega_b(0) in OMEGA_B0_RANGE), as the paper's x(0) does not.
    assert all(abs(r["sample"]["omega_b0"]) > 0.1 for r in records)
    # The sampled observer decays at least as fast as the LMI's continuous-time bound, and Assumption 1 holds
    # before the bound says it must.
    assert all(x["observer_certified"] and x["max_ratio_to_decay_bound"] < 1.0 for x in a)
    assert all(0 <= x["assumption1_measured_from_s"] <= x["assumption1_predicted_from_s"] for x in a)
    # Run C: eq. (30) to rounding along the FMUs' motion, and a wheel that comes to rest.
    c = [r["C"]["internal"] for r in records]
    assert all(x["eq30_residual"] < 1e-9 and x["max_abs_omega_w_last_10s"] < 0.05 * abs(x["omega_w_at_5s"]) for x in c)


def test_the_samples_cover_the_box(records):
    ranges = box_ranges(UncertaintyBox.default())
    for r in records:
        for name, (_, lo, hi, _) in ranges.items():
            assert lo <= r["sample"][name] <= hi
        assert r["parameters"]["A"]["controller.Tf"] == 0.0 and r["parameters"]["A"]["plant.Dw"] == 0.0
        assert r["parameters"]["A"]["controller.mb"] == r["parameters"]["A"]["plant.mb"] == r["sample"]["mb"]


@pytest.mark.parametrize(
    ("overrides", "moved"),
    [
        # The law's k = gamma alone (d1 = d2 = 0), while the claims check k = gamma + m11 d2 + D2 d1 (eq. 26).
        ({"controller.d1": 0.0, "controller.d2": 0.0}, {"lyapunov_decrease_fmu", "reaching_time_fmu"}),
        # The law's layer ten times wider than the phi the claims speak of (eq. 34).
        ({"controller.phi": 0.5}, {"lyapunov_decrease_fmu", "reaching_time_fmu"}),
        # The law's reaching gain smaller than the one the claims check (eq. 26).
        ({"controller.gamma": 1.0}, {"lyapunov_decrease_fmu"}),
        # An observer 100 times slower than the X = 2000 I whose certificate the claim checks (eq. 15).
        ({"controller.c1": 20.0, "controller.c4": 20.0}, {"observer_convergence_fmu"}),
    ],
    ids=["gain-short-of-k", "layer-too-wide", "gamma-smaller", "slow-observer"],
)
def test_a_planted_law_defect_in_the_fmus_fails_the_claims(fmus, records, overrides, moved):
    planted = [evaluate_sample(str(fmus), r["sample"], overrides=overrides) for r in records[:1]]
    verdicts = {fn(planted).id: fn(planted) for fn in CLAIMS}
    for claim_id in moved:
        claim = verdicts[claim_id]
        assert claim.verdict == FAILS, (claim_id, claim.domain, claim.reason)
        assert claim.counterexample["sample"] == records[0]["sample"]


def test_a_run_the_master_refused_is_not_counted_and_a_fall_in_run_b_fails_balance():
    refused = {"sample": {"sample": 0}, "A": {"error": "CosimError: invalid parameters"}}
    refused["B"] = {"completed": True, "balanced": False, "max_abs_theta_b": 1.6, "abs_theta_b_at_end": 1.6}
    refused["B"].update(t_fall=1.2, message="")
    failed = {"sample": {"sample": 1}, "A": {"error": "CosimError: no FMU"}, "B": {"error": "CosimError: no FMU"}}
    for fn in CLAIMS[:3]:
        claim = fn([refused, failed])
        assert claim.verdict == INCONCLUSIVE and "0 of 2" in claim.reason, claim.id
        assert {x["sample"] for x in claim.evidence["not_applicable"]} == {0, 1}
    balance = claim_balance_box([refused, failed])
    assert balance.verdict == FAILS  # a fall is the result the balance claim is about
    assert balance.evidence["per_sample"] == [FAILS, "not applicable"]
    for fn in CLAIMS[4:]:  # the observer's and Theorem 3's: no run A, or no run C, to judge
        assert fn([refused, failed]).evidence["per_sample"] == ["not applicable"] * 2
    assert balance.evidence["box_share"]["applicable"] == 1


def test_a_fall_after_the_reaching_fails_ultimate_boundedness(records):
    fell = json.loads(json.dumps(records[0]))
    fell["A"]["balanced"], fell["A"]["t_fall"] = False, 15.0
    assert claim_ultimate_boundedness_fmu([fell]).verdict == FAILS


def test_dask_workers_give_the_same_records(fmus, records):
    require_module("distributed", why="the [sweep] extra")
    on_dask = run_box(fmus, UncertaintyBox.default(), TWO, seed=20141, workers=2)
    assert json.dumps(on_dask, sort_keys=True, default=str) == json.dumps(records, sort_keys=True, default=str)


@pytest.mark.parametrize("mutant_id", ["gamma_negated", "mass_matrix_m21", "dropped_tau_d2", "sat_width"])
def test_a_defect_planted_in_the_code_the_fmus_run_fails_the_lyapunov_claim(tmp_path, records, mutant_id):
    """The FMUs built from a mutated copy of mwip.core, checked in a process that imports that copy: the
    checker's equations (verification.symbolic) are not the core's, so the defect shows as a failure."""
    mutant = next(m for m in MUTANTS if m.id == mutant_id)
    env = mutant_environment(prepare(tmp_path, mutant))
    fmus = tmp_path / "fmus"
    build = [sys.executable, "-m", "mwip_cosim.cli", "build", "--out", str(fmus)]
    build += ["--model", "MwipPlant", "--model", "TsmcNdoController"]
    subprocess.run(build, cwd=tmp_path, env=env, check=True, capture_output=True, timeout=600)
    script = (
        "import json, sys\n"
        "import mwip.core\n"
        "from verification.fmu_box import claim_lyapunov_decrease_fmu, evaluate_sample\n"
        "assert sys.argv[3] in mwip.core.__file__, mwip.core.__file__  # the mutated copy, not the repository's\n"
        "print(claim_lyapunov_decrease_fmu([evaluate_sample(sys.argv[1], json.loads(sys.argv[2]))]).verdict)\n"
    )
    args = [sys.executable, "-c", script, str(fmus), json.dumps(records[0]["sample"]), str(tmp_path)]
    out = subprocess.run(args, cwd=tmp_path, env=env, check=True, capture_output=True, text=True, timeout=600)
    assert out.stdout.split()[-1] == FAILS, out.stdout


def test_theorem_3s_comparison_bound_takes_p_under_the_held_torque(fmus):
    """Over a step the plant holds u_k: P of (30) at the step's end is the one under u_k, not the one after the
    torque's jump at t_k+1. Taken after the jump, the bound is broken on this sample of the ci profile's box by
    3.5e-4 rad/s, with the plant and the FMUs right; taken under the held torque it holds."""
    # (a sample of the box before it drew omega_b(0): the body at rest)
    sample = {"sample": 4, "mb": 298.406035, "Ib": 65.400445, "l": 0.223479, "theta_b0": 0.0252982, "tau_ex": 3.56}
    sample["omega_b0"] = 0.0
    parameters = run_parameters(sample)["B"]
    assert _run_balanced(str(fmus), parameters, HORIZON_B)["internal"]["comparison_bound_holds"]
    b = simulate_closed_loop(fmus, "tsmc-ndo", stop_time=HORIZON_B, step=1e-3, parameters=parameters)
    plant = TRUE.replace(mb=sample["mb"], Ib=sample["Ib"], l=sample["l"])
    t = np.asarray(b["time"])
    signals = _accelerations(b, plant, 100.0 * np.sin(2.0 * t + np.pi / 2))  # eq. (31) of Table 3's scenario
    after_jump = {k: v for k, v in signals.items() if k != "alpha_b_right"}
    assert internal_measures(Run(t, signals), plant)["comparison_bound_holds"]
    assert not internal_measures(Run(t, after_jump), plant)["comparison_bound_holds"]
