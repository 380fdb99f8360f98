"""The verifier itself: it catches planted defects, and the claims that are theorems come out as holding."""

from __future__ import annotations

import dataclasses
import json
import math
from xml.etree import ElementTree

import numpy as np
import pytest
from scipy.optimize import brentq

import mwip.core as core
from mwip.core import NOMINAL, TRUE, TSMC_NDO_GAINS, inertia, observer_gain
from mwip_cosim.scenario.box import UncertaintyBox
from verification import CLAIM_IDS
from verification.lmi import BAD_X, PAPER_X, certify
from verification.lyapunov import claim_lyapunov_decrease
from verification.profiles import PROFILES, Profile

QUICK = Profile("quick", max_examples=150, simulations=2, box_samples=2)
BOX = UncertaintyBox.default()


@pytest.fixture(scope="session")
def summary(verified_fmus):
    """The suite's one full verification, profile ci: the one of ``build --verified`` (tests/conftest.py)."""
    out = verified_fmus / "verification"
    return out, json.loads((out / "summary.json").read_text())


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.xdist_group("verified")
def test_a_run_of_some_claims_gives_the_full_runs_verdicts(summary, verified_fmus, tmp_path):
    """What the greedy mutation run relies on: a claim's verdict does not depend on the others checked."""
    from verification import verify

    _, full = summary
    asked = ["A_positive", "assumption1_paper_scenario"]
    some = verify(tmp_path, profile="ci", fmus_dir=verified_fmus, claims=asked)
    from verification.runner import CLAIM_IDS

    needed = {"A_positive", "observer_lmi", "observer_convergence", "assumption1_paper_scenario"}
    assert [c["id"] for c in some["claims"]] == [c for c in CLAIM_IDS if c in needed]
    verdicts = {c["id"]: (c["verdict"], c["examples"]) for c in full["claims"]}
    for c in some["claims"]:
        assert (c["verdict"], c["examples"]) == verdicts[c["id"]], c["id"]


def test_needed_claims_adds_the_prerequisites():
    from verification.runner import CLAIM_IDS, needed_claims

    assert needed_claims(None) == set(CLAIM_IDS)
    assert needed_claims(["assumption1_paper_scenario"]) == {
        "assumption1_paper_scenario",
        "observer_convergence",
        "observer_lmi",
    }
    with pytest.raises(ValueError, match="no claim 'nope'"):
        needed_claims(["nope"])


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.xdist_group("verified")
def test_summary_has_every_claim_with_its_fields(summary):
    out, on_disk = summary
    assert on_disk["profile"] == "ci"
    assert set(on_disk) >= {"claims", "profile", "seed", "versions"}
    assert [c["id"] for c in on_disk["claims"]] == list(CLAIM_IDS)
    for c in on_disk["claims"]:
        assert set(c) == {
            "id",
            "statement",
            "equation",
            "verdict",
            "domain",
            "examples",
            "evidence",
            "counterexample",
            "premises",
            "reason",
            "reproduce",
        }
        assert c["verdict"] in ("holds", "holds-on-domain", "fails", "inconclusive")
        assert c["evidence"], c["id"]
        assert c["reproduce"].startswith("mwip-cosim verify --profile ")
        assert f"--seed {on_disk['seed']}" in c["reproduce"]
        # inconclusive exactly when a premise was not met, and then with the reason
        unmet = [p["name"] for p in c["premises"] if not p["met"]]
        assert (c["verdict"] == "inconclusive") == bool(unmet) and all(name in c["reason"] for name in unmet), c["id"]
        if c["verdict"] == "fails":
            assert c["counterexample"] is not None, c["id"]
    a1 = next(c for c in on_disk["claims"] if c["id"] == "assumption1_paper_scenario")
    sup = a1["evidence"]["sup_abs_tau_tilde"]
    assert len(sup) == 2 and all(isinstance(x, float) and x >= 0 for x in sup)
    assert (a1["verdict"] == "holds") == (sup[0] <= 1.0 and sup[1] <= 1.0)
    for name in ("report.md", "report.html", "S.png", "tau_tilde.png", "reaching_time.png", "lmi_rate.png"):
        assert (out / name).stat().st_size > 0, name
    suite = ElementTree.parse(out / "junit.xml").getroot()
    assert suite.get("tests") == str(len(CLAIM_IDS))
    fails = [c["id"] for c in on_disk["claims"] if c["verdict"] == "fails"]
    assert sorted(tc.get("name") for tc in suite if tc.find("failure") is not None) == sorted(fails)
    inconclusive = [c["id"] for c in on_disk["claims"] if c["verdict"] == "inconclusive"]
    assert sorted(tc.get("name") for tc in suite if tc.find("skipped") is not None) == sorted(inconclusive)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.xdist_group("verified")
def test_theorems_come_out_as_holding(summary):
    """A > 0 is proven, (29) is an algebraic identity under Assumption 1, X = 2000 I has a certificate."""
    verdicts = {c["id"]: c["verdict"] for c in summary[1]["claims"]}
    assert verdicts["A_positive"] == "holds"
    assert verdicts["lyapunov_decrease"] == "holds"
    assert verdicts["observer_lmi"] == "holds"


def test_planted_sign_flip_in_the_law_is_caught():
    def flipped(k_hat, theta_b, omega_b, ref, tau_hat, c, gamma, d1, d2, phi):
        u, S = core.tsmc_ndo_torque(k_hat, theta_b, omega_b, ref, tau_hat, c, gamma, d1, d2, phi)
        _, D2, _ = core.nominal_body_dynamics(k_hat, theta_b, omega_b)
        k = core.switching_gain(k_hat.m11, D2, gamma, d1, d2)
        return u - 2.0 * k * core.switching(S, phi) / D2, S  # + k sw(S) becomes - k sw(S)

    claim = claim_lyapunov_decrease(BOX, QUICK, 1, law=flipped)
    assert claim.verdict == "fails"
    assert claim.counterexample["A_S_Sdot"] > claim.counterexample["bound"]


@pytest.mark.parametrize("gamma", [0.0, -1.0])
def test_planted_nonpositive_gamma_is_caught(gamma):
    claim = claim_lyapunov_decrease(BOX, QUICK, 1, gains=dataclasses.replace(TSMC_NDO_GAINS, gamma=gamma))
    assert claim.verdict == "fails"


def test_planted_too_weak_gain_is_caught():
    """d1 = d2 = 0 in k (26) while the drawn error still fills Assumption 1's box of the real law: caught."""

    def weak(k_hat, theta_b, omega_b, ref, tau_hat, c, gamma, d1, d2, phi):
        return core.tsmc_ndo_torque(k_hat, theta_b, omega_b, ref, tau_hat, c, gamma, 0.0, 0.0, phi)

    assert claim_lyapunov_decrease(BOX, QUICK, 1, law=weak).verdict == "fails"


def test_real_law_holds_in_the_quick_profile():
    assert claim_lyapunov_decrease(BOX, QUICK, 1).verdict == "holds"


def test_bad_observer_gain_gets_no_certificate():
    """c1 = c4 = 0, c2 = c3 = 2000 meets (15) but the error dynamics are unstable: no certificate."""
    cert = certify(BAD_X, math.pi / 2)
    assert not cert.certified and "no certificate" in cert.message
    L = np.array(observer_gain(inertia(NOMINAL), BAD_X, 1.0)).reshape(2, 2)
    assert np.linalg.eigvals(-L).real.max() > 0  # independently: -X M^-1 has an unstable eigenvalue


def test_paper_gain_certificate_residual():
    """P L + L^T P - 2 alpha P is PSD on the domain (checked here independently of the solver)."""
    cert = certify(PAPER_X, math.pi)
    assert cert.certified and cert.alpha > 0
    P = np.array(cert.P)
    assert np.linalg.eigvalsh(P).min() > 0
    for theta in np.linspace(-math.pi, math.pi, 97):
        L = np.array(observer_gain(inertia(NOMINAL), PAPER_X, math.cos(theta))).reshape(2, 2)
        Q = P @ L + L.T @ P - 2 * cert.alpha * P
        assert np.linalg.eigvalsh(Q).min() >= -1e-6 * np.linalg.norm(P, 2)
    # no certificate can beat the slowest eigenvalue of L
    slowest = min(
        np.linalg.eigvals(np.array(observer_gain(inertia(NOMINAL), PAPER_X, math.cos(th))).reshape(2, 2)).real.min()
        for th in np.linspace(-math.pi, math.pi, 97)
    )
    assert cert.alpha <= slowest * (1 + 1e-6)


def test_wrong_observer_gain_fails_the_convergence_check():
    from verification.simulation import claim_observer_convergence, paper_run

    paper = paper_run(t_end=2.0)
    cert = certify(PAPER_X, math.pi)
    good = claim_observer_convergence(cert, QUICK, 3, paper)
    wrong = dataclasses.replace(TSMC_NDO_GAINS, c1=200.0, c4=200.0)  # the observer runs 10x slower than certified
    bad = claim_observer_convergence(cert, QUICK, 3, paper, gains=wrong)
    assert good.verdict == "holds"
    assert bad.verdict == "fails" and bad.counterexample is not None


def test_planted_observer_sign_error_is_caught(monkeypatch):
    import mwip_cosim.reference.continuous as reference
    from verification.simulation import claim_observer_convergence, paper_run

    def flipped(*args):
        dz = core.observer_rhs(*args)
        return (-dz[0], -dz[1])

    monkeypatch.setattr(reference, "observer_rhs", flipped)
    paper = paper_run(t_end=0.3)
    claim = claim_observer_convergence(certify(PAPER_X, math.pi), QUICK, 3, paper)
    assert claim.verdict == "fails"


def test_q_positive_counterexample_and_certified_angle():
    """hypothesis finds Q <= 0 for the true set; the certified angle is the root of Q, found here by brentq."""
    from verification.bounds import claim_q_positive

    claim = claim_q_positive(BOX, QUICK, 1)
    assert claim.verdict == "holds-on-domain"
    k = inertia(TRUE)
    root = brentq(lambda th: k.m11 + k.m12 * math.cos(th), 0.5 * math.pi, math.pi)
    assert claim.evidence["certified_angle_true_rad"] == pytest.approx(root, rel=1e-9)
    ce = claim.counterexample
    assert ce["Q"] <= 0 and abs(ce["theta_b"]) >= root - 1e-9


def test_a_positive_holds_and_its_proof_identity_is_checked():
    from verification.bounds import a_lower_bound_identity, claim_a_positive

    assert a_lower_bound_identity()
    claim = claim_a_positive(BOX, QUICK, 1)
    assert claim.verdict == "holds" and claim.counterexample is None
    assert claim.evidence["D2_positive_nominal_all_theta"]


def test_box_parsing():
    box = UncertaintyBox.parse("mb=150:400")
    assert box.mb == (150.0, 400.0) and box.l == UncertaintyBox.default().l
    for bad in ("mb=400:150", "x=1:2", "mb=a:b"):
        with pytest.raises(ValueError):
            UncertaintyBox.parse(bad)


def test_profiles():
    assert PROFILES["thorough"].max_examples >= 10_000
    assert PROFILES["ci"].max_examples < PROFILES["thorough"].max_examples


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.xdist_group("verified")
def test_docs_verdict_table_is_the_computed_one(summary):
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "docs" / "verification.md").read_text()
    for c in summary[1]["claims"]:
        row = next(line for line in readme.splitlines() if line.startswith(f"| `{c['id']}` |"))
        assert row.rstrip().endswith(f"| {c['verdict']} |"), (c["id"], c["verdict"], row)


@pytest.mark.parametrize("inner_gamma", [0.0, -1.0])
def test_planted_law_with_a_hidden_nonpositive_gamma_is_caught(inner_gamma):
    """The gains say gamma = 3 but the law uses another: only the property can see it (corners of the box)."""

    def law(k_hat, theta_b, omega_b, ref, tau_hat, c, gamma, d1, d2, phi):
        return core.tsmc_ndo_torque(k_hat, theta_b, omega_b, ref, tau_hat, c, inner_gamma, d1, d2, phi)

    claim = claim_lyapunov_decrease(BOX, QUICK, 1, law=law)
    assert claim.verdict == "fails" and claim.counterexample is not None


def test_a_verdict_given_while_a_premise_failed_becomes_inconclusive():
    """The Claim type itself refuses a finding that rests on an unmet premise."""
    from verification.claims import HOLDS, INCONCLUSIVE, Claim, Premise

    premises = [Premise("the loop stays balanced", False, "fell at t = 3.2 s"), Premise("horizon long enough", True)]
    claim = Claim("x", "s", "eq. (1)", HOLDS, "d", 1, {"m": 1.0}, premises=premises)
    assert claim.verdict == INCONCLUSIVE
    assert claim.reason == "premise not met: the loop stays balanced (fell at t = 3.2 s)"
    assert claim.evidence["verdict_if_premises_held"] == HOLDS
    assert Claim("y", "s", "eq. (1)", HOLDS, "d", 1, premises=premises[1:]).verdict == HOLDS
    with pytest.raises(ValueError, match="needs its reason"):
        Claim("z", "s", "eq. (1)", INCONCLUSIVE, "d", 1)


@pytest.fixture(scope="module")
def reaching():
    from verification.simulation import reaching_cases

    return reaching_cases()


def test_reaching_time_envelope_of_eq29_is_a_check_that_can_break(reaching):
    """Along the runs where Assumption 1 fails, |S| leaves eq. (29)'s envelope: the check sees it."""
    from verification.simulation import claim_reaching_time

    assert claim_reaching_time(reaching).verdict == "holds"
    outside = [c for c in reaching if not c["assumption1_held"]]
    assert outside and max(c["max_abs_S_above_path_envelope"] for c in outside) > 1e-3
    # Planted: count every run as if Assumption 1 held along it: the claim must fail.
    lying = [{**c, "assumption1_held": True} for c in reaching]
    claim = claim_reaching_time(lying)
    assert claim.verdict == "fails" and claim.counterexample["max_abs_S_above_path_envelope"] > 1e-3
    # Every run lasts longer than its bound, and the bound is long (the old 40 s could never exceed it).
    assert all(c["horizon"] >= c["bound"] > 40.0 for c in reaching)


def test_reaching_time_without_a_run_that_meets_its_premises_is_inconclusive(reaching):
    from verification.simulation import claim_reaching_time

    claim = claim_reaching_time([{**c, "assumption1_held": False} for c in reaching])
    assert claim.verdict == "inconclusive" and "keeps Assumption 1" in claim.reason


def test_internal_dynamics_of_a_loop_that_fell_is_inconclusive():
    """The check used to read 0 <= 0 as holds when the robot fell; its premise now says it fell."""
    from verification.simulation import claim_internal_dynamics, inprocess_run

    calm = inprocess_run(60.0, disturbance=(0.0, 2.0, 0.0))
    assert claim_internal_dynamics(calm, calm).premises[0].met
    fallen = dataclasses.replace(calm, signals={**calm.signals, "theta_b": calm.signals["theta_b"] + 2.0})
    claim = claim_internal_dynamics(fallen, calm)
    assert claim.verdict == "inconclusive" and "stay balanced" in claim.reason


def test_ultimate_bound_is_judged_on_runs_under_theorem_2s_premises_and_can_fail():
    """The paper's run violates Assumption 1 (not judged); a run that ended before Tf has no verdict; a run
    under the premises whose S leaves the layer (planted) fails the claim."""
    from verification.simulation import assumption1_run, claim_finite_time_convergence, paper_run

    paper, calm = paper_run(t_end=6.0), assumption1_run(t_end=3.0)
    claim = claim_finite_time_convergence(paper, calm=calm)
    assert claim.verdict == "holds" and claim.examples == 1  # only the run under the premises is judged
    assert not claim.evidence["runs"]["paper"]["assumption1_held"]
    short = paper_run(t_end=0.5)
    assert claim_finite_time_convergence(short, calm=short).verdict == "inconclusive"
    kicked = calm.signals["S"].copy()
    kicked[len(kicked) // 2] = 2 * TSMC_NDO_GAINS.phi  # planted: S leaves the layer once
    planted = dataclasses.replace(calm, signals={**calm.signals, "S": kicked})
    failed = claim_finite_time_convergence(paper, calm=planted)
    assert failed.verdict == "fails" and failed.counterexample["run"] == "assumption1_run"


@pytest.mark.parametrize(
    ("defect", "law_gains"),
    [
        ("gamma negated", lambda c, gamma, d1, d2: (c, -gamma, d1, d2)),
        ("D2 d1 term dropped", lambda c, gamma, d1, d2: (c, gamma, 0.0, d2)),
        ("k halved", lambda c, gamma, d1, d2: (c, gamma / 2, d1 / 2, d2 / 2)),
    ],
)
def test_reaching_time_catches_a_law_whose_gain_falls_short_of_k(monkeypatch, defect, law_gains):
    """The law's switching gain planted short of eq. (26)'s k: the tight envelope of eq. (29) breaks."""
    import mwip_cosim.reference.continuous as continuous
    from verification.simulation import claim_reaching_time, reaching_cases

    real = continuous.tsmc_ndo_torque

    def planted(k_hat, theta_b, omega_b, reference, tau_d_hat, c, gamma, d1, d2, phi):
        return real(k_hat, theta_b, omega_b, reference, tau_d_hat, *law_gains(c, gamma, d1, d2), phi)

    monkeypatch.setattr(continuous, "tsmc_ndo_torque", planted)
    claim = claim_reaching_time(reaching_cases())
    assert claim.verdict == "fails", (defect, claim.verdict, claim.reason)
