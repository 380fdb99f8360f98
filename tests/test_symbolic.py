"""The symbolic check of eq. (29) (``verification.symbolic``): it holds on the real code, and planted defects
in the code's law, the code's plant or the symbolic law itself are caught."""

from __future__ import annotations

import math

import sympy as sp

import mwip.core.control
import mwip.core.model
from verification import symbolic
from verification.claims import FAILS, HOLDS, INCONCLUSIVE


def test_claim_holds_on_the_real_code():
    claim = symbolic.claim_surface_dynamics_eq29()
    assert claim.verdict == HOLDS, claim
    assert claim.id == "surface_dynamics_eq29"
    assert claim.evidence["residual_nominal"] == "0"
    assert claim.evidence["max_rel_error_alpha_b"] <= symbolic.TIE_TOLERANCE
    assert claim.evidence["max_rel_error_u"] <= symbolic.TIE_TOLERANCE
    assert claim.counterexample is None
    assert all(p.met for p in claim.premises)


def test_identities_and_the_mismatch_term():
    out = symbolic.surface_dynamics_check(points=4)
    # Eq. (29) is an identity once tau_d is the lumped disturbance of eq. (8), whatever the plant.
    assert out["residual_lumped"] == "0"
    # The structured mismatch term and the switching-gain ratio agree with the cancelled S' - S'_(29).
    assert out["mismatch_structure_residual"] == "0"
    assert out["switching_gain_residual"] == "0"
    # Equal body (mb, Ib, l) and no friction: no mismatch; each difference alone leaves one.
    assert out["mismatch_same_body"] == "0"
    assert set(out["depends_on"]) == {"Delta_m11", "Delta_m12", "Delta_m22", "Delta_Gb", "Dw", "Db"}
    assert set(out["depends_on_body"]) == {"m_b", "I_b", "l"}
    # With the nominal body, the extra term is the friction through eq. (20): -A^-1 (m^11 F2 - D2 F1).
    s = symbolic
    cb = sp.cos(s.thb)
    F1, F2 = (s.Dw + s.Db) * s.ww - s.Db * s.wb, s.Dw * s.ww
    A = s.m11h * s.m22h - (s.m12h * cb) ** 2
    expected = -(s.m11h * F2 - (s.m11h + s.m12h * cb) * F1) / A
    built = s.build_surface_dynamics()
    assert s._zero(built["mismatch_friction_only"] - expected) == 0


def test_planted_sign_error_in_the_codes_law_is_detected(monkeypatch):
    original = mwip.core.control.tsmc_ndo_torque

    def wrong_sign(k_hat, theta_b, omega_b, reference, tau_d_hat, c, gamma, d1, d2, phi):
        u, S = original(k_hat, theta_b, omega_b, reference, tau_d_hat, c, gamma, d1, d2, phi)
        D2 = k_hat.m11 + k_hat.m12 * math.cos(theta_b)
        return u - 2.0 * k_hat.m11 * tau_d_hat[1] / D2, S  # -m^11 tau^d2 instead of +m^11 tau^d2 in (25)

    monkeypatch.setattr(mwip.core.control, "tsmc_ndo_torque", wrong_sign)
    tie = symbolic.tie_to_code(symbolic.build_surface_dynamics(), points=6)
    assert tie["max_rel_error_u"] > 1e-3
    claim = symbolic.claim_surface_dynamics_eq29()
    assert claim.verdict in (FAILS, INCONCLUSIVE)
    assert claim.verdict == FAILS  # the plant still matches: the code's closed loop is not eq. (29)
    assert "law_vs_code" in claim.counterexample


def test_planted_defect_in_the_codes_plant_makes_it_inconclusive(monkeypatch):
    original = mwip.core.model.accelerations

    def wrong_plant(k, Dw, Db, theta_b, omega_w, omega_b, torque):
        alpha_w, alpha_b = original(k, Dw, Db, theta_b, omega_w, omega_b, torque)
        return alpha_w, alpha_b * (1.0 + 1e-6)

    monkeypatch.setattr(mwip.core.model, "accelerations", wrong_plant)
    claim = symbolic.claim_surface_dynamics_eq29()
    assert claim.verdict == INCONCLUSIVE
    assert "the symbolic model matches the code" in claim.reason


def test_planted_sign_error_in_the_symbolic_law_fails():
    claim = symbolic.claim_surface_dynamics_eq29(law_sign_error=True)
    assert claim.verdict == FAILS
    assert claim.counterexample["residual_nominal"] != "0"
    # The flipped m^11 tau^d2 term is exactly what remains: 2 m^11 tau^d2 / A.
    s = symbolic
    residual = s.build_surface_dynamics(law_sign_error=True)["residual_nominal"]
    A = s.m11h * s.m22h - (s.m12h * sp.cos(s.thb)) ** 2
    assert s._zero(residual - 2 * s.m11h * s.tdh2 / A) == 0


def test_a_residual_that_vanishes_only_through_sin2_plus_cos2_is_zero():
    """sin and cos are independent symbols for speed; a residual zero only modulo sin^2 + cos^2 = 1 is still 0."""
    th, c = symbolic.thb, symbolic.c
    assert symbolic._zero(sp.sin(th) ** 2 + sp.cos(th) ** 2 - 1) == 0
    assert symbolic._zero(c * sp.sin(th) ** 3 + c * sp.sin(th) * sp.cos(th) ** 2 - c * sp.sin(th)) == 0
    assert symbolic._zero((sp.sin(th) ** 2 - 1) / (1 + c) + sp.cos(th) ** 2 / (1 + c)) == 0
    # Not zero for every theta_b: kept, and shown non-zero.
    for expr in (sp.sin(th) - sp.cos(th), sp.sin(th) ** 2 + sp.cos(th) ** 2 - 1 + c * sp.sin(th)):
        assert symbolic._zero(expr) != 0
        assert symbolic._nonzero_somewhere(symbolic._zero(expr))
