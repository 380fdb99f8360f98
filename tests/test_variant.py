"""Variants of the verification (``verify --set``): checked like the FMUs check them, read only where declared,
and carried into every check that depends on them, the FMU runs included."""

from __future__ import annotations

import math

import pytest
from fmpy import read_model_description

from mwip.core import NOMINAL, PAPER_DISTURBANCE, PAPER_INITIAL_STATE, TRUE, TSMC_NDO_GAINS
from mwip_cosim.cli import main
from mwip_cosim.scenario.box import UncertaintyBox
from verification.bounds import claim_a_positive, claim_q_positive
from verification.claims import FAILS, HOLDS
from verification.fmu_box import claim_lyapunov_decrease_fmu, evaluate_sample, run_parameters
from verification.lmi import claim_observer_lmi
from verification.profiles import Profile
from verification.report import dependency_rows, markdown
from verification.runner import CLAIM_IDS, CLAIM_INPUTS, reproduce_command
from verification.variant import DEFAULTS, INPUTS, PAPER_VARIANT, Variant

ONE = Profile("one", max_examples=20, simulations=1, box_samples=1)


def test_the_default_variant_is_the_paper_and_the_fmus_start_values(fmus):
    v = PAPER_VARIANT
    assert (v.plant, v.nominal, v.gains) == (TRUE, NOMINAL, TSMC_NDO_GAINS)
    assert (v.x0, v.disturbance) == (PAPER_INITIAL_STATE, PAPER_DISTURBANCE)
    assert v.box == UncertaintyBox.default()
    # The names and start values are the built FMUs' own.
    for component, model in (("plant", "MwipPlant"), ("controller", "TsmcNdoController")):
        md = read_model_description(str(fmus / f"{model}.fmu"))
        built = {f"{component}.{p.name}": float(p.start) for p in md.modelVariables if p.causality == "parameter"}
        assert built == {k: val for k, val in DEFAULTS.items() if k.startswith(f"{component}.")}


def test_a_variant_changes_what_it_names_and_nothing_else():
    v = Variant.parse({"plant.mb": "300", "controller.gamma": 5, "controller.c4": "1500", "plant.theta_b0": "-0.1"})
    assert v.plant == TRUE.replace(mb=300.0) and v.nominal == NOMINAL
    assert v.gains.gamma == 5.0 and v.X == (2000.0, 0.0, 0.0, 1500.0)
    assert v.x0 == (0.0, 0.0, -0.1, 0.0)
    # The default box follows the plant's body (nominal 210.6 to true 300, widened by 20 %).
    assert v.box.mb == pytest.approx((0.8 * 210.6, 1.2 * 300.0))
    # The box's runs sample the plant's body and theta_b(0) themselves.
    assert v.box_fmu_parameters == {"controller.gamma": 5.0, "controller.c4": 1500.0}
    given = UncertaintyBox.parse("mb=100:200")
    assert Variant.parse({"plant.mb": 300}, given).box == given


@pytest.mark.parametrize(
    ("items", "message"),
    [
        ({"plant.xyz": 1}, "not a parameter of the verified FMUs (plant's parameters are"),
        ({"observer.c1": 1}, "components: plant, controller"),
        ({"plant.mb": "heavy"}, "not a number"),
        ({"plant.mb": "inf"}, "not a finite number"),
        ({"controller.gamma": -1}, "controller: parameter gamma = -1.0 is out of range"),
        ({"controller.c1": 0, "controller.c4": 0}, "is singular"),
        ({"plant.theta_b0": 2.0}, "plant: parameter theta_b0"),
    ],
)
def test_values_the_fmus_would_refuse_are_refused_first(items, message):
    with pytest.raises(ValueError, match="^--set") as info:
        Variant.parse(items)
    assert message in str(info.value)


def test_cli_refuses_a_bad_variant_with_one_line(capsys, tmp_path):
    assert main(["verify", "--set", "controller.gamma=-2", "--out", str(tmp_path), "-q"]) == 2
    # argparse's usage line, then the one line that says what is wrong.
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("usage:") and len(err) == 2
    assert err[1].startswith("mwip-cosim: error: --set") and "gamma = -2.0 is out of range" in err[1]
    assert main(["verify", "--set", "gamma=2", "--out", str(tmp_path), "-q"]) == 2
    assert "instance.variable=value" in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()


def test_every_claim_declares_its_inputs_and_reads_nothing_else():
    assert list(CLAIM_INPUTS) == list(CLAIM_IDS)
    assert all(set(inputs) <= set(INPUTS) for inputs in CLAIM_INPUTS.values())
    view = PAPER_VARIANT.view(("X", "nominal"))
    assert view.X == TSMC_NDO_GAINS.X and view.nominal == NOMINAL
    with pytest.raises(AttributeError, match="declare it"):
        view.plant  # noqa: B018 - the read is the test
    with pytest.raises(ValueError, match="unknown variant input"):
        PAPER_VARIANT.view(("everything",))


def test_dependencies_follow_the_declared_inputs():
    v = Variant.parse({"controller.c1": 1500})
    deps = {claim: v.depends_on(inputs) for claim, inputs in CLAIM_INPUTS.items()}
    assert deps["surface_dynamics_eq29"] == []
    assert deps["observer_lmi"] == [f"controller.{n}" for n in ("mw", "Iw", "r", "mb", "Ib", "l", "g")] + [
        f"controller.c{i}" for i in (1, 2, 3, 4)
    ]
    assert "plant.theta_b0" not in deps["balance_box"] and "plant.theta_b0" in deps["assumption1_paper_scenario"]
    # The initial rate: no dependency of the box claims, which sample it; one of the paper's scenario.
    assert "plant.omega_b0" not in deps["balance_box"] and "plant.omega_b0" in deps["assumption1_paper_scenario"]
    # With --box, the sampled body is no dependency of the box claims.
    boxed_deps = Variant.parse({"plant.mb": 300}, UncertaintyBox.default()).depends_on(CLAIM_INPUTS["balance_box"])
    assert not {"plant.mb", "plant.Ib", "plant.l"} & set(boxed_deps) and "plant.Dw" in boxed_deps
    assert set(deps["assumption1_paper_scenario"]) == set(DEFAULTS)
    # A box given explicitly depends on no parameter.
    boxed = Variant.parse({}, UncertaintyBox.default())
    assert boxed.depends_on(("box",)) == []
    assert PAPER_VARIANT.depends_on(("box",)) == [
        "plant.mb", "plant.Ib", "plant.l", "controller.mb", "controller.Ib", "controller.l"
    ]  # fmt: skip
    summary = {"dependencies": deps, "variant": v.as_dict(), "claims": [], "box": {}, "profile": "x", "seed": 1}
    rows = {claim: (names, moved) for claim, names, moved in dependency_rows(summary)}
    assert rows["observer_lmi"][1] == "controller.c1" and rows["A_positive"][1] == "no"
    assert rows["surface_dynamics_eq29"][0] == "none"
    text = markdown({**summary, "versions": {}}, [])
    assert "controller.c1 = 1500.0 (verify --set)" in text and "| `observer_lmi` |" in text


def test_reproduce_command_carries_the_variant():
    v = Variant.parse({"controller.gamma": "5", "plant.Dw": 2})
    command = reproduce_command("ci", 7, UncertaintyBox.default(), None, v)
    assert command.endswith("--set controller.gamma=5.0 --set plant.Dw=2.0") and "--box" not in command
    # A box equal to the paper's default, given with a heavier body: without --box the rerun would draw
    # another box (around the variant's bodies), so the command states it.
    heavy = Variant.parse({"plant.mb": 350}, UncertaintyBox.default())
    assert "--box mb=" in reproduce_command("ci", 7, heavy.box, None, heavy)


def test_analytic_claims_use_the_variant():
    """Each analytic check reads the variant's values: a changed parameter moves its evidence or its verdict."""
    paper_q = claim_q_positive(UncertaintyBox.default(), ONE, 1)
    # A longer wheel-to-body arm (l) makes m12 larger: Q = m11 + m12 cos(theta_b) is positive on a smaller range.
    v = Variant.parse({"plant.l": 0.6})
    q = claim_q_positive(v.box, ONE, 1, v.nominal, v.plant)
    assert q.evidence["certified_angle_true_rad"] < paper_q.evidence["certified_angle_true_rad"]
    a = claim_a_positive(PAPER_VARIANT.box, ONE, 1, Variant.parse({"controller.mb": 400}).nominal)
    assert (
        a.evidence["A_lower_bound_nominal"]
        > claim_a_positive(PAPER_VARIANT.box, ONE, 1).evidence["A_lower_bound_nominal"]
    )
    # An observer gain without a decay certificate: the LMI claim on it fails, where Table 3's holds.
    swapped = Variant.parse({"controller.c1": 0, "controller.c2": 2000, "controller.c3": 2000, "controller.c4": 0})
    claim, cert, _ = claim_observer_lmi(rate_curve=False, X=swapped.X, nominal=swapped.nominal)
    assert cert.X == swapped.X and "X = [[0, 2000], [2000, 0]]" in claim.domain
    assert claim.verdict == FAILS and claim_observer_lmi(rate_curve=False)[0].verdict == HOLDS


@pytest.mark.integration
def test_the_variant_reaches_the_fmus_of_the_box_runs(fmus):
    """The variant's gamma is set in both runs' FMUs: judged with it, eq. (29) holds; judged with Table 3's
    gamma while the FMUs run the variant's, the FMUs' S no longer matches the law the claim checks."""
    v = Variant.parse({"controller.gamma": 12.0})
    sample = {"mb": 260.0, "Ib": 60.0, "l": 0.29, "theta_b0": -0.3, "omega_b0": 0.5, "tau_ex": 20.0}
    params = run_parameters(sample, v.box_fmu_parameters)
    assert params["A"]["controller.gamma"] == params["B"]["controller.gamma"] == 12.0
    # Run A sets its own (frictionless, constant tau_ex); run B keeps the FMUs' disturbance (eq. 31).
    assert params["A"]["plant.Dw"] == 0.0 and "plant.tau_ex_amplitude" not in params["B"]
    assert params["A"]["plant.theta_b0"] == params["B"]["plant.theta_b0"] == -0.3
    assert params["A"]["plant.omega_b0"] == params["B"]["plant.omega_b0"] == params["C"]["plant.omega_b0"] == 0.5
    matched = evaluate_sample(str(fmus), sample, v.gains, base=v.box_fmu_parameters)
    assert claim_lyapunov_decrease_fmu([matched]).verdict == HOLDS
    mismatched = evaluate_sample(str(fmus), sample, TSMC_NDO_GAINS, base=v.box_fmu_parameters)
    assert claim_lyapunov_decrease_fmu([mismatched]).verdict == FAILS
    assert math.isfinite(matched["A"]["max_rel_Sdot_vs_eq29"])
