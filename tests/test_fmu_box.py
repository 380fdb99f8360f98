"""The closed-loop claims through the FMUs over the box (verification.fmu_box): they hold on the FMUs as
built, fail on FMUs whose law is planted short of what the claims check, and give their Clopper-Pearson bound."""

from __future__ import annotations

import json
import math

import pytest
from scipy.stats import binom

from mwip_cosim.scenario.box import UncertaintyBox
from verification.claims import FAILS, HOLDS, INCONCLUSIVE
from verification.fmu_box import (
    box_ranges,
    claim_balance_box,
    claim_lyapunov_decrease_fmu,
    claim_reaching_time_fmu,
    claim_ultimate_boundedness_fmu,
    clopper_pearson_lower,
    evaluate_sample,
    run_box,
)
from verification.profiles import Profile

pytestmark = pytest.mark.integration

TWO = Profile("two", max_examples=1, simulations=1, box_samples=2)
CLAIMS = (claim_lyapunov_decrease_fmu, claim_reaching_time_fmu, claim_ultimate_boundedness_fmu, claim_balance_box)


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
    a = [r["A"] for r in records]
    # Run A starts outside the layer (v off), steps there while Assumption 1 holds, and reaches the layer
    # no later than eq. (29)'s envelope, which it follows closely.
    assert all(x["starts_outside_layer"] and x["intervals_outside_layer_assumption1"] > 1000 for x in a)
    assert all(0.98 < x["ratio_to_tight_bound"] <= 1.0 for x in a)
    assert all(x["ratio_to_global_bound"] < 0.2 for x in a)
    # The FMUs' S follows the plant's motion: the trapezoid of S' from the true plant's acceleration.
    assert all(x["max_S_change_minus_trapezoid_of_measured_Sdot"] < 1e-5 for x in a)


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
    ],
    ids=["gain-short-of-k", "layer-too-wide"],
)
def test_a_planted_law_defect_in_the_fmus_fails_the_claims(fmus, records, overrides, moved):
    planted = [evaluate_sample(str(fmus), r["sample"], overrides=overrides) for r in records[:1]]
    verdicts = {fn(planted).id: fn(planted) for fn in CLAIMS}
    for claim_id in moved:
        claim = verdicts[claim_id]
        assert claim.verdict == FAILS, (claim_id, claim.domain, claim.reason)
        assert claim.counterexample["sample"] == records[0]["sample"]


def test_a_run_that_fell_or_failed_is_not_counted():
    fell = {
        "sample": {"sample": 0},
        "A": {"completed": True, "balanced": False, "message": ""},
        "B": {"completed": True, "balanced": False, "max_abs_theta_b": 1.6, "abs_theta_b_at_end": 1.6},
    }
    fell["B"]["t_fall"] = 1.2
    failed = {"sample": {"sample": 1}, "error": "CosimError: plant: doStep failed"}
    for fn in CLAIMS[:3]:
        claim = fn([fell, failed])
        assert claim.verdict == INCONCLUSIVE and "0 of 2" in claim.reason, claim.id
        assert {x["sample"] for x in claim.evidence["not_applicable"]} == {0, 1}
    balance = claim_balance_box([fell, failed])
    assert balance.verdict == FAILS  # a fall is the result the balance claim is about
    assert balance.evidence["box_share"]["applicable"] == 1


def test_dask_workers_give_the_same_records(fmus, records):
    pytest.importorskip("distributed")
    on_dask = run_box(fmus, UncertaintyBox.default(), TWO, seed=20141, workers=2)
    assert json.dumps(on_dask, sort_keys=True, default=str) == json.dumps(records, sort_keys=True, default=str)


def test_tau_ex_of_run_a_is_constant(records):
    params = records[0]["parameters"]["A"]
    assert params["plant.tau_ex_omega"] == 0.0 and params["plant.tau_ex_phase"] == math.pi / 2
