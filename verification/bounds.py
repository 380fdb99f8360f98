r"""The bounds ``A > 0`` (17), ``D2 > 0`` (the divisor of the law 25) and ``Q > 0`` (30).

Proof that ``A > 0`` for every positive parameter set and every ``theta_b``
----------------------------------------------------------------------------
``A = m11 m22 - (m12 cos theta_b)^2 >= m11 m22 - m12^2`` because ``cos^2 <= 1``
and, expanding the constants of eq. (3),

.. math::

    m_{11} m_{22} - m_{12}^2 = m_b r^2 I_b + m_w r^2 (m_b l^2 + I_b) + I_w (m_b l^2 + I_b),

a sum of products of positive numbers. :func:`a_lower_bound_identity` checks
this expansion symbolically with sympy at every run.

``D2 = m11 + m12 cos theta_b`` and ``Q`` (the same expression, with the true
parameters) are positive wherever ``cos theta_b > -m11/m12``: always when
``m11 >= m12``, else for ``|theta_b| < arccos(-m11/m12)``. ``m11/m12`` falls
as ``mb`` and ``l`` grow, so over a box its minimum is at the corner with the
largest ``mb`` and ``l``.
"""

from __future__ import annotations

import math

from hypothesis import strategies as st

from mwip.core import NOMINAL, TRUE, MwipParams, det_mass_matrix, inertia, mass_matrix
from mwip_cosim.scenario.box import UncertaintyBox

from .box import params_in
from .claims import FAILS, HOLDS, HOLDS_ON_DOMAIN, Claim
from .profiles import Profile, run_property


def a_lower_bound_identity() -> bool:
    """Check with sympy that ``m11 m22 - m12^2`` expands to the positive sum in the module docstring.

    Returns
    -------
    bool
        True if the identity holds symbolically (eq. 3 and eq. 17).
    """
    import sympy as sp

    mw, Iw, r, mb, Ib, l = sp.symbols("m_w I_w r m_b I_b l", positive=True)  # noqa: E741
    m11 = (mb + mw) * r**2 + Iw
    m12 = mb * l * r
    m22 = mb * l**2 + Ib
    positive_sum = mb * r**2 * Ib + mw * r**2 * (mb * l**2 + Ib) + Iw * (mb * l**2 + Ib)
    return sp.expand(m11 * m22 - m12**2 - positive_sum) == 0


def positive_angle(*params: MwipParams) -> float:
    """Largest ``theta*`` with ``m11 + m12 cos(theta_b) > 0`` for all ``|theta_b| < theta*`` (pi: all angles).

    Parameters
    ----------
    *params : MwipParams
        Parameter sets (e.g. the corners of a box); ``theta*`` holds for all of them.

    Returns
    -------
    float
        ``theta*`` [rad], from the constants of eq. (3): the smallest over ``params``.
    """
    ks = [inertia(p) for p in params]
    return min(math.pi if k.m11 > k.m12 else math.acos(-k.m11 / k.m12) for k in ks)


def _d2(p: MwipParams, theta_b: float) -> float:
    """``m11 + m12 cos theta_b``: D2 of (18) with nominal parameters, Q of (30) with true ones (row 2 of M)."""
    m11, _, d2, _ = mass_matrix(inertia(p), math.cos(theta_b))
    return d2


def claim_a_positive(box: UncertaintyBox, profile: Profile, seed: int, nominal: MwipParams = NOMINAL) -> Claim:
    """``A = det M^ > 0`` (17) and ``D2 > 0`` (the divisor of the law 25), over theta_b and the box.

    Parameters
    ----------
    box : UncertaintyBox
        Body-parameter ranges.
    profile : Profile
        Examples per property.
    seed : int
        Hypothesis seed.
    nominal : MwipParams, optional
        The controller's model (its wheel and gravity with the box's bodies; ``D2`` of its own body).

    Returns
    -------
    Claim
        The verdict.
    """
    proof = a_lower_bound_identity()
    angles = st.floats(-math.pi, math.pi)
    a_run = run_property(
        st.tuples(params_in(box, nominal), angles),
        lambda x: -det_mass_matrix(inertia(x[0]), math.cos(x[1])),
        profile,
        seed,
    )
    d2_nominal = run_property(angles, lambda th: -_d2(nominal, th), profile, seed + 1)
    d2_box = run_property(st.tuples(params_in(box, nominal), angles), lambda x: -_d2(x[0], x[1]), profile, seed + 2)
    box_angle = positive_angle(*box.corners(nominal))
    d2_box_in = run_property(
        st.tuples(params_in(box, nominal), st.floats(-box_angle, box_angle, exclude_min=True, exclude_max=True)),
        lambda x: -_d2(x[0], x[1]),
        profile,
        seed + 3,
    )
    k = inertia(nominal)
    a_holds = proof and a_run.counterexample is None
    evidence = {
        "A_lower_bound_symbolic_identity": proof,
        "A_lower_bound_nominal": k.m11 * k.m22 - k.m12**2,
        "A_min_over_box_found": -a_run.worst,
        "D2_min_nominal": k.m11 - k.m12,
        "D2_positive_nominal_all_theta": d2_nominal.counterexample is None,
        "D2_positive_box_all_theta": d2_box.counterexample is None,
        "D2_certified_box_angle_rad": box_angle,
        "D2_positive_box_inside_angle": d2_box_in.counterexample is None,
        "box": box.as_dict(),
    }
    if d2_box.counterexample is not None:
        p, th = d2_box.counterexample
        evidence["D2_box_counterexample"] = {"mb": p.mb, "Ib": p.Ib, "l": p.l, "theta_b": th, "D2": _d2(p, th)}
    counterexample = None
    if a_run.counterexample is not None:
        p, th = a_run.counterexample
        counterexample = {
            "mb": p.mb,
            "Ib": p.Ib,
            "l": p.l,
            "theta_b": th,
            "A": det_mass_matrix(inertia(p), math.cos(th)),
        }
    verdict = HOLDS if a_holds else FAILS
    return Claim(
        id="A_positive",
        statement="A = det M^(q) = m11 m22 - (m12 cos theta_b)^2 > 0 for every theta_b; the verdict is on A. "
        "The law's divisor D2 = m11 + m12 cos theta_b is checked alongside (evidence and domain)",
        equation="(17); D2 in (18), (25)",
        verdict=verdict,
        domain=(
            "A > 0: every theta_b and every positive parameter set (proof in verification/bounds.py, "
            "checked symbolically), property-tested over the box. D2 > 0: "
            + (
                f"every theta_b for the nominal model (D2 >= m11 - m12 = {k.m11 - k.m12:.3f})"
                if d2_nominal.counterexample is None
                else f"for the nominal model only |theta_b| < {positive_angle(nominal):.4f} rad"
            )
            + f"; over the box only for |theta_b| < {box_angle:.4f} rad"
            + (
                " (a nominal model at the box's heavy corner makes D2 <= 0 with the body hanging down)"
                if d2_box.counterexample is not None
                else ""
            )
        ),
        examples=a_run.examples + d2_nominal.examples + d2_box.examples + d2_box_in.examples,
        evidence=evidence,
        counterexample=counterexample,
    )


def claim_q_positive(
    box: UncertaintyBox, profile: Profile, seed: int, nominal: MwipParams = NOMINAL, plant: MwipParams = TRUE
) -> Claim:
    """``Q = m11 + m12 cos theta_b > 0`` (30) for the nominal set, the true set and the box, over all theta_b.

    Parameters
    ----------
    box, profile, seed
        As in :func:`claim_a_positive`.
    nominal : MwipParams, optional
        The controller's model.
    plant : MwipParams, optional
        The true plant (its wheel with the box's bodies).

    Returns
    -------
    Claim
        The verdict, with hypothesis's shrunk counterexample where Q <= 0.
    """
    angles = st.floats(-math.pi, math.pi)
    q = _d2
    runs = {
        "nominal": run_property(angles, lambda th: -q(nominal, th), profile, seed),
        "true": run_property(angles, lambda th: -q(plant, th), profile, seed + 1),
        "box": run_property(st.tuples(params_in(box, plant), angles), lambda x: -q(*x), profile, seed + 2),
    }
    box_angle = positive_angle(*box.corners(plant))
    certified = run_property(
        st.tuples(params_in(box, plant), st.floats(-box_angle, box_angle, exclude_min=True, exclude_max=True)),
        lambda x: -q(*x),
        profile,
        seed + 3,
    )
    failing = {name: r for name, r in runs.items() if r.counterexample is not None}
    counterexample = None
    if "true" in failing:
        th = failing["true"].counterexample
        counterexample = {"set": "true", "theta_b": th, "Q": q(plant, th)}
    elif "nominal" in failing:
        th = failing["nominal"].counterexample
        counterexample = {"set": "nominal", "theta_b": th, "Q": q(nominal, th)}
    elif "box" in failing:
        p, th = failing["box"].counterexample
        counterexample = {"set": "box", "mb": p.mb, "Ib": p.Ib, "l": p.l, "theta_b": th, "Q": q(p, th)}

    def every(p: MwipParams) -> str:
        angle = positive_angle(p)
        return "every theta_b" if angle >= math.pi else f"|theta_b| < {angle:.4f} rad"

    if not failing:
        verdict, domain = HOLDS, "every theta_b, for the nominal set, the true set and the whole box"
    elif certified.counterexample is None:
        verdict = HOLDS_ON_DOMAIN
        domain = (
            f"nominal set: {every(nominal)}; true set: {every(plant)}; "
            f"whole box: |theta_b| < {box_angle:.4f} rad (includes the upright operating range |theta_b| < pi/2, "
            "where Q >= m11 > 0)"
        )
    else:
        verdict, domain = FAILS, "no certified domain found"
    return Claim(
        id="Q_positive",
        statement="Q(t) = m11 + m12 cos theta_b > 0 (used by Theorem 3 for the internal dynamics)",
        equation="(30), Theorem 3",
        verdict=verdict,
        domain=domain,
        examples=sum(r.examples for r in runs.values()) + certified.examples,
        evidence={
            "fails_for": sorted(failing),
            "Q_min_nominal": inertia(nominal).m11 - inertia(nominal).m12,
            "Q_min_true": inertia(plant).m11 - inertia(plant).m12,
            "certified_angle_nominal_rad": positive_angle(nominal),
            "certified_angle_true_rad": positive_angle(plant),
            "certified_angle_box_rad": box_angle,
            "box": box.as_dict(),
        },
        counterexample=counterexample,
    )
