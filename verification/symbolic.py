r"""A symbolic check (sympy) that the closed loop's ``S'`` is eq. (29) of [1]_, and what it becomes off-nominal.

The plant is written here from the equations, not from the code: eq. (4) with the terms of eq. (5) and
the true constants ``m11, m12, m22, Gb, Dw, Db``, solved for ``q''`` by Cramer's rule. The law (25) with
the gain (26) is written from its formula with the nominal constants ``m^11, m^12, m^22, G^b``, and
``sgn(S)`` is a free symbol ``sigma`` (the proof of Theorem 2 never uses more than ``sigma S = |S|``).
Then

.. math::

    \dot S = \ddot\theta_b + c \dot\theta_b - \ddot v - c \dot v \quad \text{(the derivative of (23))}

is compared with the paper's form of eq. (29),

.. math::

    \dot S_{(29)} = -A^{-1} \left[k\,\mathrm{sgn}(S) - \hat m_{11} \tilde\tau_{d2} + D_2 \tilde\tau_{d1}\right],
    \quad \tilde\tau_d = \tau_d - \hat\tau_d,

(so that ``V' = S S' = -A^-1 k |S| + A^-1 S [m^11 tau~d2 - D2 tau~d1]``, the first line of (29)).

Three results:

- **nominal**: with the true constants equal to the nominal ones and no friction, the lumped disturbance
  of eq. (7) is exactly ``tau_ext = (tau_ex, 0)``; the residual ``S' - S'_(29)`` must cancel to 0;
- **lumped, any plant**: with ``tau_d`` defined by eq. (8) from the true plant's ``q''``, the residual is 0
  for *any* true constants: eq. (29) is then an identity, and all the mismatch hides in ``tau_d``, which
  depends on ``u`` (hence on ``tau^d`` and ``sgn(S)``) through ``Delta M q''`` -- not an exogenous signal;
- **mismatch**: with the disturbance taken as its exogenous part ``tau_ext`` only, the extra term is

  .. math::

      \dot S - \dot S_{(29)} = (\rho - 1)(\dot S_{(29)} - w)
          + \frac{f - (D_2/\hat D_2) \hat f + D_2 F_1 - m_{11} F_2}{A},
      \quad \rho = \frac{D_2 / A}{\hat D_2 / \hat A}, \quad w = c\dot\theta_b - \ddot v - c \dot v,

  with ``f, D2, A`` of eqs. (17), (20) in the true constants and ``F`` of eq. (5); this form is checked
  against the cancelled ``S' - S'_(29)``. ``rho`` also scales the switching term ``k sgn(S)``. The term
  depends on each of ``m11 - m^11, m12 - m^12, m22 - m^22, Gb - G^b`` (all zero when ``mb, Ib, l`` equal
  their nominal values, since ``mw, Iw, r, g`` are shared, eq. (2); each of ``mb``, ``Ib``, ``l`` alone
  already leaves it non-zero) and on the friction ``Dw, Db``.

The symbolic model is tied to the code the FMUs run by evaluating it at random points against
:func:`mwip.core.model.accelerations` and :func:`mwip.core.control.tsmc_ndo_torque` (looked up on their
modules at call time, so a patched core is what gets checked).

References
----------
.. [1] S. Ri et al., Math. Probl. Eng. 2014, 284216.
"""

from __future__ import annotations

import random
import time
from functools import lru_cache
from typing import Any

import sympy as sp

from mwip.core import NOMINAL, TRUE, Inertia, inertia
from mwip.core import control as core_control
from mwip.core import model as core_model

from .claims import FAILS, HOLDS, Claim, Premise

#: Largest relative error, ``|symbolic - code| / max(|code|, 1)``, accepted by the numeric tie to the code.
TIE_TOLERANCE = 1e-9

# State, reference, gains, estimate, external torque and sgn(S), eqs. (23), (25), (26).
thb, wb, ww = sp.symbols("theta_b omega_b omega_w", real=True)
v, vd, vdd = sp.symbols("v v_dot v_ddot", real=True)
c, gamma, d1, d2 = sp.symbols("c gamma d1 d2", positive=True)
tdh1, tdh2, tau_ex = sp.symbols("tau_d1_hat tau_d2_hat tau_ex", real=True)
sigma = sp.Symbol("sigma", real=True)  # sgn(S): only sigma S = |S| is used by eq. (29)
# Nominal constants (the controller's and the observer's) and true constants (the plant's), eq. (2).
m11h, m12h, m22h, Gbh = sp.symbols("m11_hat m12_hat m22_hat Gb_hat", positive=True)
m11, m12, m22, Gb = sp.symbols("m11 m12 m22 Gb", positive=True)
Dw, Db = sp.symbols("Dw Db", nonnegative=True)
# The differences true - nominal, to name what the mismatch term depends on.
dm11, dm12, dm22, dgb = sp.symbols("Delta_m11 Delta_m12 Delta_m22 Delta_Gb", real=True)
# Physical parameters of eq. (2): the body's are the ones that differ (Table 2).
mw, Iw, r, g = sp.symbols("m_w I_w r g", positive=True)
mb, Ib, ll, mbh, Ibh, llh = sp.symbols("m_b I_b l m_b_hat I_b_hat l_hat", positive=True)

#: The extra term of ``S'`` off-nominal, in words; :func:`build_surface_dynamics` checks it against the
#: cancelled ``S' - S'_(29)``. ``f, D2, A`` are those of eqs. (17), (20) with the true constants.
MISMATCH_FORMULA = (
    "S' - S'_(29) = (rho - 1) (S'_(29) - w) + [f - (D2/D^2) f^ + D2 F1 - m11 F2] / A, "
    "rho = (D2/A) / (D^2/A^), w = c theta_b' - v'' - c v', F = ((Dw + Db) theta_w' - Db theta_b', Dw theta_w')"
)

_TRUE_TO_NOMINAL = {m11: m11h, m12: m12h, m22: m22h, Gb: Gbh}
_NO_FRICTION = {Dw: 0, Db: 0}


def _plant(
    k11: sp.Expr, k12: sp.Expr, k22: sp.Expr, kG: sp.Expr, fw: sp.Expr, fb: sp.Expr, torque: sp.Expr
) -> tuple[sp.Expr, sp.Expr]:
    """``q''`` solved from eq. (4) with the terms of eq. (5), by Cramer's rule (M is 2x2, not symmetric)."""
    cb, sb = sp.cos(thb), sp.sin(thb)
    M = sp.Matrix([[k11, k12 * cb], [k11 + k12 * cb, k22 + k12 * cb]])
    N = sp.Matrix([-k12 * wb**2 * sb, -kG * sb - k12 * wb**2 * sb])
    F = sp.Matrix([(fw + fb) * ww - fb * wb, fw * ww])
    rhs = sp.Matrix([torque, 0]) - N - F
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    # Cramer's rule for theta_w'' and theta_b'' (avoids a generic inverse, keeps the expression small).
    alpha_w = (M[1, 1] * rhs[0] - M[0, 1] * rhs[1]) / det
    alpha_b = (M[0, 0] * rhs[1] - M[1, 0] * rhs[0]) / det
    return alpha_w, alpha_b


def _nominal_terms() -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """``f``, ``D2`` and ``A`` of eqs. (17), (20), from the nominal constants."""
    cb, sb = sp.cos(thb), sp.sin(thb)
    D2 = m11h + m12h * cb
    A = m11h * m22h - (m12h * cb) ** 2
    f = m11h * Gbh * sb - m12h**2 * wb**2 * sb * cb
    return f, D2, A


def _gain() -> sp.Expr:
    """``k = gamma + m^11 d2 + D2 d1``, eq. (26); ``|D2| = D2`` where the law is defined (``D2 > 0``)."""
    _, D2, _ = _nominal_terms()
    return gamma + m11h * d2 + D2 * d1


def _lumped(alpha_w: sp.Expr, alpha_b: sp.Expr, u: sp.Expr) -> sp.Matrix:
    """``tau_d = M^ q'' + N^ - (u, 0)``, eq. (8), with the nominal constants and the true ``q''``."""
    cb, sb = sp.cos(thb), sp.sin(thb)
    Mh = sp.Matrix([[m11h, m12h * cb], [m11h + m12h * cb, m22h + m12h * cb]])
    Nh = sp.Matrix([-m12h * wb**2 * sb, -Gbh * sb - m12h * wb**2 * sb])
    return Mh * sp.Matrix([alpha_w, alpha_b]) + Nh - sp.Matrix([u, 0])


def _law(law_sign_error: bool) -> tuple[sp.Expr, sp.Expr]:
    """The law (25) with the gain (26) and ``sgn(S) = sigma``; optionally with one term's sign flipped."""
    f, D2, A = _nominal_terms()
    k = _gain()
    # The planted defect flips the sign of the m^11 tau^d2 term: the kind of slip a re-typed law makes.
    s = -1 if law_sign_error else 1
    u = (f + s * m11h * tdh2 - D2 * tdh1 + A * (c * wb - vdd - c * vd) + k * sigma) / D2
    return u, k


def _paper_form(k: sp.Expr, tilde1: sp.Expr, tilde2: sp.Expr) -> sp.Expr:
    """``S'`` as eq. (29) writes it: ``-A^-1 [k sgn(S) - m^11 tau~d2 + D2 tau~d1]``."""
    _, D2, A = _nominal_terms()
    return -(k * sigma - m11h * tilde2 + D2 * tilde1) / A


# sin(theta_b) and cos(theta_b) as plain symbols: the expressions are then rational functions of
# independent symbols, which ``cancel`` handles in seconds where ``simplify`` takes minutes. A rational
# function that is 0 with cos and sin independent is 0 for every theta_b; one that is not is reduced modulo
# sin^2 + cos^2 - 1 before it counts as non-zero (_zero).
_COS, _SIN = sp.symbols("cos_theta_b sin_theta_b", real=True)
_TRIG = {sp.cos(thb): _COS, sp.sin(thb): _SIN}
_UNTRIG = {_COS: sp.cos(thb), _SIN: sp.sin(thb)}


def _zero(expr: sp.Expr) -> sp.Expr:
    """Cancel ``expr`` to one reduced fraction; ``0`` exactly when it is identically zero."""
    polynomial_form = sp.together(sp.sympify(expr).subs(_TRIG))
    numerator, _ = sp.fraction(polynomial_form)
    gens = sorted(numerator.free_symbols, key=str)
    # The fast test first: the expanded numerator over the common denominator.
    if (sp.expand(numerator) == 0) if not gens else sp.Poly(numerator, *gens).is_zero:
        return sp.S.Zero
    if _SIN in gens:
        # Not zero with sin and cos independent; zero for every theta_b only if it vanishes modulo
        # sin^2 + cos^2 - 1. The remainder a + b sin (a, b free of sin) is zero for every theta_b iff a = b = 0
        # (theta_b -> -theta_b flips sin alone), so a non-zero remainder proves a non-zero residual.
        remainder = sp.rem(sp.Poly(numerator, *gens), sp.Poly(_SIN**2 + _COS**2 - 1, *gens), _SIN)
        if remainder.is_zero:
            return sp.S.Zero
    return sp.cancel(polynomial_form).subs(_UNTRIG)


def _nonzero_somewhere(expr: sp.Expr, seed: int = 29) -> bool:
    """Whether ``expr`` is not identically zero, shown by one exact evaluation at a rational point.

    A single non-zero value proves it (a zero value would prove nothing, so several points are tried).
    The angle is a Pythagorean one, ``cos = 3/5, sin = 4/5``, so the point is a real ``theta_b``.
    """
    rng = random.Random(seed)
    expr = sp.sympify(expr).subs(_TRIG).subs({_COS: sp.Rational(3, 5), _SIN: sp.Rational(4, 5)})
    names = sorted(expr.free_symbols, key=str)
    for _ in range(3):
        value = expr.subs({s: sp.Rational(rng.randint(1, 97), rng.randint(1, 13)) for s in names})
        if value.is_finite and value != 0:  # a pole of a denominator proves nothing either
            return True
    return False


def build_surface_dynamics(law_sign_error: bool = False) -> dict[str, Any]:
    r"""Build ``S'`` of the closed loop, eqs. (4), (23), (25)-(26), and the residuals against eq. (29).

    The sympy work (a few seconds) is done once per ``law_sign_error`` and cached: it does not depend on
    the code, so a patched core is still checked afresh by :func:`tie_to_code`.

    Parameters
    ----------
    law_sign_error : bool, optional
        Plant a defect in the symbolic law (25): the sign of its ``m^11 tau^d2`` term is flipped. The
        nominal residual is then non-zero (and the law no longer matches the code's). For the tests.

    Returns
    -------
    dict
        Sympy expressions: ``"u"`` (the law), ``"k"`` (eq. 26), ``"S"`` (eq. 23), ``"alpha_b"`` (the true
        plant's ``theta_b''``, eq. 4, as a function of ``u + tau_ex``: argument symbol ``"torque"``),
        ``"Sdot"`` (with the law substituted), ``"residual_nominal"``, ``"residual_lumped"``,
        ``"mismatch"`` (the extra term with the disturbance taken as ``tau_ext``, in its structured form),
        ``"mismatch_raw"`` (the same, cancelled to one fraction), ``"mismatch_structure_residual"`` (their
        difference: 0), ``"mismatch_delta"`` (the structured form in the differences ``Delta_*``),
        ``"mismatch_friction_only"`` (the extra term when the body is nominal), ``"mismatch_same_body"``
        (physical parameters, ``mb, Ib, l`` equal and no friction: 0), ``"switching_gain_ratio"``
        (``rho``, the coefficient of ``sgn(S)`` in ``S'`` over that of eq. (29)),
        ``"switching_gain_residual"`` (that coefficient's ratio minus ``rho``: 0), ``"depends_on"`` (the
        differences and frictions each of which alone leaves the extra term non-zero) and
        ``"depends_on_body"`` (the same for ``m_b``, ``I_b``, ``l``), and ``"symbolic_seconds"`` (the
        time the sympy work took when it was done).
    """
    return dict(_build(law_sign_error))


@lru_cache(maxsize=2)
def _build(law_sign_error: bool) -> dict[str, Any]:
    """The work of :func:`build_surface_dynamics`, cached (sympy expressions are immutable)."""
    start = time.perf_counter()
    torque = sp.Symbol("torque", real=True)
    _, alpha_b_of_torque = _plant(m11, m12, m22, Gb, Dw, Db, torque)
    u, k = _law(law_sign_error)
    S = wb + c * thb - vd - c * v  # eq. (23)

    # The closed loop: the true plant (4) driven by u of (25) plus the matched external torque.
    alpha_w, alpha_b = _plant(m11, m12, m22, Gb, Dw, Db, u + tau_ex)
    Sdot = alpha_b + c * wb - vdd - c * vd  # d/dt of eq. (23)

    # Nominal model: true = nominal, no friction, so eq. (7) gives tau_d = tau_ext = (tau_ex, 0).
    Sdot_nominal = Sdot.subs(_TRUE_TO_NOMINAL).subs(_NO_FRICTION)
    residual_nominal = _zero(Sdot_nominal - _paper_form(k, tau_ex - tdh1, -tdh2))

    # Any plant, tau_d from eq. (8) with the true q'': tau_d = M^ q'' + N^ - tau.
    cb, sb = sp.cos(thb), sp.sin(thb)
    tau_d = _lumped(alpha_w, alpha_b, u)
    residual_lumped = _zero(Sdot - _paper_form(k, tau_d[0] - tdh1, tau_d[1] - tdh2))

    # Off-nominal, with the disturbance taken as its exogenous part tau_ext: the extra term of S'.
    mismatch_raw = _zero(Sdot - _paper_form(k, tau_ex - tdh1, -tdh2))
    # Its structure, derived by hand and checked here: with rho = (D2/A) / (D^2/A^) (how much harder u
    # pushes theta_b'' in the true plant than the law assumes) and w = c theta_b' - v'' - c v',
    #   S' - S'_(29) = (rho - 1) (S'_(29) - w) + [f - (D2/D^2) f^ + D2 F1 - m11 F2] / A,
    # where f, D2, A are those of eqs. (17), (20) with the true constants and F = (F1, F2) of eq. (5).
    f_hat, D2_hat, A_hat = _nominal_terms()
    D2_true = m11 + m12 * cb
    A_true = m11 * m22 - (m12 * cb) ** 2
    f_true = m11 * Gb * sb - m12**2 * wb**2 * sb * cb
    F1, F2 = (Dw + Db) * ww - Db * wb, Dw * ww
    rho = (D2_true / A_true) / (D2_hat / A_hat)
    w = c * wb - vdd - c * vd
    paper = _paper_form(k, tau_ex - tdh1, -tdh2)
    mismatch = (rho - 1) * (paper - w) + (f_true - D2_true / D2_hat * f_hat + D2_true * F1 - m11 * F2) / A_true
    mismatch_structure_residual = _zero(mismatch_raw - mismatch)
    # The coefficient of sgn(S) in S' over that of eq. (29), -k/A^: rho, checked, not assumed.
    switching_gain_ratio = rho
    switching_gain_residual = _zero(sp.diff(Sdot, sigma) / (-k / A_hat) - rho)
    # Which differences the extra term depends on: each one alone (the others zero) must leave it non-zero.
    delta = {m11: m11h + dm11, m12: m12h + dm12, m22: m22h + dm22, Gb: Gbh + dgb}
    mismatch_delta = mismatch.subs(delta)
    differences = (dm11, dm12, dm22, dgb, Dw, Db)
    depends_on = []
    for one in differences:
        alone = mismatch_delta.subs({other: 0 for other in differences if other is not one})
        if _nonzero_somewhere(alone):
            depends_on.append(one.name)
    mismatch_friction_only = sp.factor(_zero(mismatch_delta.subs({dm11: 0, dm12: 0, dm22: 0, dgb: 0})))
    physical = {
        m11: (mb + mw) * r**2 + Iw,
        m12: mb * ll * r,
        m22: mb * ll**2 + Ib,
        Gb: mb * g * ll,
        m11h: (mbh + mw) * r**2 + Iw,
        m12h: mbh * llh * r,
        m22h: mbh * llh**2 + Ibh,
        Gbh: mbh * g * llh,
    }
    same_body = {mb: mbh, Ib: Ibh, ll: llh, **_NO_FRICTION}
    mismatch_physical = mismatch.subs(physical)
    mismatch_same_body = _zero(mismatch_physical.subs(same_body))
    # And which body parameter alone (the other two equal, no friction) already leaves a mismatch.
    depends_on_body = []
    for one, nominal in ((mb, mbh), (Ib, Ibh), (ll, llh)):
        others = {key: val for key, val in same_body.items() if key is not one}
        if _nonzero_somewhere(mismatch_physical.subs(others)):
            depends_on_body.append(nominal.name.removesuffix("_hat"))
    return {
        "u": u,
        "k": k,
        "S": S,
        "torque": torque,
        "alpha_b": alpha_b_of_torque,
        "Sdot": Sdot,
        "residual_nominal": residual_nominal,
        "residual_lumped": residual_lumped,
        "mismatch": mismatch,
        "mismatch_raw": mismatch_raw,
        "mismatch_structure_residual": mismatch_structure_residual,
        "mismatch_delta": mismatch_delta,
        "mismatch_friction_only": mismatch_friction_only,
        "mismatch_same_body": mismatch_same_body,
        "switching_gain_ratio": switching_gain_ratio,
        "switching_gain_residual": switching_gain_residual,
        "depends_on": tuple(depends_on),
        "depends_on_body": tuple(depends_on_body),
        "symbolic_seconds": time.perf_counter() - start,
    }


@lru_cache(maxsize=1)
def numeric_model() -> dict[str, Any]:
    """The equations as written in this module, lambdified for numpy: a check of the FMUs that shares no code.

    :mod:`verification.fmu_box` measures what the FMUs do against these, not against :mod:`mwip.core`
    (the code the FMUs run): a defect planted in the core then shows as a difference. They are tied to the
    paper's equations by :func:`claim_surface_dynamics_eq29` and to the core by :func:`tie_to_code`.

    Returns
    -------
    dict of str to callable
        ``"accelerations"(theta_b, omega_b, omega_w, m11, m12, m22, Gb, Dw, Db, torque)``: the true plant's
        ``(theta_w'', theta_b'')``, eqs. (4)-(5). ``"lumped"(theta_b, omega_b, alpha_w, alpha_b, u, m11^,
        m12^, m22^, Gb^)``: ``tau_d = M^ q'' + N^ - (u, 0)``, eq. (8). ``"A"(theta_b, m11^, m12^, m22^)``:
        eq. (17). ``"k"(theta_b, gamma, d1, d2, m11^, m12^)``: eq. (26). ``"eq29"(theta_b, sgn(S), tau_tilde1,
        tau_tilde2, gamma, d1, d2, m11^, m12^, m22^)``: ``S'`` of eq. (29); ``"eq29_abs_rate"`` (the same
        arguments without ``sgn(S)``): ``-A^-1 (k - |m11^ tau_tilde2 - D2 tau_tilde1|)``, the largest
        ``d|S|/dt`` it allows.
    """
    torque, aw, ab, u = sp.symbols("torque alpha_w alpha_b u", real=True)
    alpha = _plant(m11, m12, m22, Gb, Dw, Db, torque)
    tilde1, tilde2 = sp.symbols("tau_tilde1 tau_tilde2", real=True)
    _, D2, A = _nominal_terms()
    k = _gain()
    gains = (gamma, d1, d2, m11h, m12h, m22h)
    return {
        "accelerations": sp.lambdify((thb, wb, ww, m11, m12, m22, Gb, Dw, Db, torque), alpha, "numpy"),
        "lumped": sp.lambdify((thb, wb, aw, ab, u, m11h, m12h, m22h, Gbh), tuple(_lumped(aw, ab, u)), "numpy"),
        "A": sp.lambdify((thb, m11h, m12h, m22h), A, "numpy"),
        "k": sp.lambdify((thb, *gains[:5]), k, "numpy"),
        # Eq. (29) in its one form here (_paper_form), and the largest d|S|/dt it allows whatever sgn(S).
        "eq29": sp.lambdify((thb, sigma, tilde1, tilde2, *gains), _paper_form(k, tilde1, tilde2), "numpy"),
        "eq29_abs_rate": sp.lambdify(
            (thb, tilde1, tilde2, *gains), -(k - sp.Abs(m11h * tilde2 - D2 * tilde1)) / A, "numpy"
        ),
    }


def _relative(a: float, b: float) -> float:
    """``|a - b| / max(|b|, 1)``: relative for large values, absolute near zero (where relative is undefined)."""
    return abs(a - b) / max(abs(b), 1.0)


def tie_to_code(built: dict[str, Any], points: int = 12, seed: int = 2014) -> dict[str, Any]:
    """Evaluate the symbolic plant, surface and law against :mod:`mwip.core` at random points.

    The core's functions are looked up on their modules (``mwip.core.model.accelerations``,
    ``mwip.core.control.tsmc_ndo_torque``) at call time, so a monkeypatched core is what gets checked.
    The law is called with ``phi = 0`` (the ``sgn`` of eq. (25)) and ``sigma`` is set to the sign of the
    symbolic ``S``.

    Parameters
    ----------
    built : dict
        The output of :func:`build_surface_dynamics`.
    points : int, optional
        Random points; each draws a state, a reference, gains and an estimate, and alternates the
        parameter sets: the paper's (Table 2, true plant and nominal model) and random ones.
    seed : int, optional
        Seed of the random points.

    Returns
    -------
    dict
        ``max_rel_error_alpha_b`` (the true plant's ``theta_b''`` against ``accelerations``),
        ``max_rel_error_u`` and ``max_rel_error_S`` (against ``tsmc_ndo_torque``), each
        ``|symbolic - code| / max(|code|, 1)``; ``worst_u_point`` (the point of the largest law error)
        and ``points``.
    """
    args_plant = (thb, wb, ww, m11, m12, m22, Gb, Dw, Db, built["torque"])
    alpha_b = sp.lambdify(args_plant, built["alpha_b"], "math")
    args_law = (thb, wb, v, vd, vdd, c, gamma, d1, d2, tdh1, tdh2, m11h, m12h, m22h, Gbh, sigma)
    law = sp.lambdify(args_law, built["u"], "math")
    surf = sp.lambdify((thb, wb, v, vd, c), built["S"], "math")
    rng = random.Random(seed)
    paper_true, paper_nominal = inertia(TRUE), inertia(NOMINAL)
    err_a = err_u = err_s = 0.0
    worst: dict[str, float] = {}
    for i in range(points):
        if i % 2 == 0:
            kt, kh, fw, fb = paper_true, paper_nominal, TRUE.Dw, TRUE.Db
        else:
            # Random positive constants with m11 m22 > m12^2 (a physical, invertible M).
            kt = Inertia(rng.uniform(5, 40), rng.uniform(1, 20), rng.uniform(50, 150), rng.uniform(100, 2000))
            kh = Inertia(rng.uniform(5, 40), rng.uniform(1, 20), rng.uniform(50, 150), rng.uniform(100, 2000))
            fw, fb = rng.uniform(0, 10), rng.uniform(0, 1)
        th, om, omw = rng.uniform(-1.2, 1.2), rng.uniform(-3, 3), rng.uniform(-5, 5)
        ref = (rng.uniform(-0.3, 0.3), rng.uniform(-1, 1), rng.uniform(-3, 3))
        cc, gg, e1, e2 = rng.uniform(0.5, 5), rng.uniform(0.5, 5), rng.uniform(0, 3), rng.uniform(0, 3)
        est = (rng.uniform(-200, 200), rng.uniform(-200, 200))
        torque = rng.uniform(-300, 300)

        code_a = core_model.accelerations(kt, fw, fb, th, omw, om, torque)[1]
        sym_a = alpha_b(th, om, omw, *kt, fw, fb, torque)
        err_a = max(err_a, _relative(sym_a, code_a))

        sym_s = surf(th, om, ref[0], ref[1], cc)
        sgn = float((sym_s > 0) - (sym_s < 0))
        code_u, code_s = core_control.tsmc_ndo_torque(kh, th, om, ref, est, cc, gg, e1, e2, 0.0)
        sym_u = law(th, om, *ref, cc, gg, e1, e2, *est, *kh, sgn)
        err_s = max(err_s, _relative(sym_s, code_s))
        e_u = _relative(sym_u, code_u)
        if e_u >= err_u:
            err_u = e_u
            worst = {"theta_b": th, "omega_b": om, "u_symbolic": sym_u, "u_code": code_u, "rel_error": e_u}
    return {
        "max_rel_error_alpha_b": err_a,
        "max_rel_error_u": err_u,
        "max_rel_error_S": err_s,
        "worst_u_point": worst,
        "points": points,
    }


def surface_dynamics_check(law_sign_error: bool = False, points: int = 12, seed: int = 2014) -> dict[str, Any]:
    """Check eq. (29) symbolically and tie the symbolic model to the code; see the module's docstring.

    Parameters
    ----------
    law_sign_error : bool, optional
        Plant a sign error in the symbolic law (25), see :func:`build_surface_dynamics`.
    points : int, optional
        Random points of the numeric tie to the code, see :func:`tie_to_code`.
    seed : int, optional
        Seed of those points.

    Returns
    -------
    dict
        ``residual_nominal`` (str, ``"0"`` when ``S'`` is eq. (29) under the nominal model),
        ``residual_lumped`` (str, ``"0"`` when eq. (29) is an identity with ``tau_d`` of eq. (8) for any
        plant), ``mismatch`` (str, the extra term off-nominal with the disturbance taken as ``tau_ext``),
        ``mismatch_formula`` (:data:`MISMATCH_FORMULA`), ``mismatch_structure_residual`` and
        ``switching_gain_residual`` (str, ``"0"`` when the structured form is right),
        ``mismatch_friction_only`` (str), ``mismatch_same_body`` (str, ``"0"`` when equal ``mb, Ib, l`` and
        no friction remove it), ``switching_gain_ratio`` (str), ``depends_on`` and ``depends_on_body``
        (list of str), ``mismatch_expr`` (the sympy expression), the tie errors of :func:`tie_to_code`,
        ``symbolic_seconds`` (the sympy work, when it was done: it is cached) and ``seconds`` (this call).
    """
    start = time.perf_counter()
    built = build_surface_dynamics(law_sign_error=law_sign_error)
    tie = tie_to_code(built, points=points, seed=seed)
    return {
        "residual_nominal": str(built["residual_nominal"]),
        "residual_lumped": str(built["residual_lumped"]),
        "mismatch": str(built["mismatch"]),
        "mismatch_formula": MISMATCH_FORMULA,
        "mismatch_structure_residual": str(built["mismatch_structure_residual"]),
        "switching_gain_residual": str(built["switching_gain_residual"]),
        "mismatch_friction_only": str(built["mismatch_friction_only"]),
        "mismatch_same_body": str(built["mismatch_same_body"]),
        "switching_gain_ratio": str(built["switching_gain_ratio"]),
        "depends_on": list(built["depends_on"]),
        "depends_on_body": list(built["depends_on_body"]),
        "mismatch_expr": built["mismatch"],
        **tie,
        "symbolic_seconds": built["symbolic_seconds"],
        "seconds": time.perf_counter() - start,
    }


def claim_surface_dynamics_eq29(law_sign_error: bool = False) -> Claim:
    """The claim that the closed loop's ``S'`` is eq. (29) under the nominal model, checked symbolically.

    Holds when the nominal residual cancels to exactly 0 and the code's law (25) matches the symbolic one
    within :data:`TIE_TOLERANCE` (``S'`` is affine in ``u`` with the non-zero slope ``-D2/A``, so a code law
    that differs from the symbolic one gives an ``S'`` that is not eq. (29): a failure, not a broken check).
    The premise is that the symbolic plant (4) and surface (23) match the code the FMUs run; if they do
    not, the symbolic result says nothing about the code and the verdict is inconclusive.

    Parameters
    ----------
    law_sign_error : bool, optional
        Plant a sign error in the symbolic law (25), for the tests; see :func:`build_surface_dynamics`.

    Returns
    -------
    Claim
        ``surface_dynamics_eq29``.
    """
    out = surface_dynamics_check(law_sign_error=law_sign_error)
    model_ok = out["max_rel_error_alpha_b"] <= TIE_TOLERANCE and out["max_rel_error_S"] <= TIE_TOLERANCE
    law_ok = out["max_rel_error_u"] <= TIE_TOLERANCE
    residual_ok = out["residual_nominal"] == "0"
    evidence = {k: val for k, val in out.items() if k not in ("mismatch_expr", "worst_u_point")}
    counterexample = None
    if not (residual_ok and law_ok):
        counterexample = {"residual_nominal": out["residual_nominal"]}
        if not law_ok:
            counterexample["law_vs_code"] = out["worst_u_point"]
    return Claim(
        id="surface_dynamics_eq29",
        statement="Ṡ of the closed loop equals eq. (29) under the nominal model",
        equation="eqs. (4), (23), (25), (26), (29)",
        verdict=HOLDS if residual_ok and law_ok else FAILS,
        domain="symbolic, every state, reference, gain and estimate (D2 > 0, A > 0); tie to the code at "
        f"{out['points']} random points",
        examples=out["points"],
        evidence=evidence,
        counterexample=counterexample,
        premises=[
            Premise(
                "the symbolic model matches the code the FMUs run",
                model_ok,
                f"max rel. error of theta_b'' vs mwip.core.accelerations {out['max_rel_error_alpha_b']:.1e}, "
                f"of S vs tsmc_ndo_torque {out['max_rel_error_S']:.1e} (tolerance {TIE_TOLERANCE:.0e})",
            )
        ],
    )
