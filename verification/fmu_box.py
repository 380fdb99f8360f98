r"""Closed-loop claims through the FMUs, over the uncertainty box, with Clopper-Pearson bounds.

Each point of a scrambled Sobol sample (:func:`mwip_cosim.scenario.box.draw_samples`, the sweep's
sampler) over the body parameters of the verification's box, ``theta_b(0)``, ``omega_b(0)`` and a constant ``tau_ex``
is co-simulated three times by the project's master on the FMU files of the build, the code the FMUs run:

- **run A**, *matched, augmenting function off*: the controller's model is the plant (the sample's body,
  the plant's wheel and g), the plant has no friction, ``tau_ex`` is constant, and ``controller.Tf = 0`` switches
  ``v`` off, so ``S(0) = omega_b(0) + c theta_b(0)`` starts outside the boundary layer and the loop must reach
  it. Then ``tau_d = (tau_ex, 0)`` is constant (eq. 7); the observer's error decays and Assumption 1
  holds from some ``t1`` on, measured: the setting of Theorem 2, and of the observer's decay certificate
  (eqs. 11-12, the LMI of :mod:`verification.lmi` for the run's nominal model).
- **run B**, *the paper's design*: the sample's body on the true plant (friction included) under the
  controller with its nominal model, ``tau_ex`` of eq. (31), the cubic on (Table 2 and Section 4, or a
  variant's values).
- **run C**, run B *without* ``tau_ex``, for 5 of the wheel's time constants ``Q/Dw`` (eq. 30): Theorem 3's
  decay of ``theta_w'``.

What is measured comes from the FMUs' outputs: ``S`` from ``controller.S``, the state from the plant,
``u`` and ``tau_d_hat`` from the controller. The checker's equations are those written in
:mod:`verification.symbolic` (:func:`~verification.symbolic.numeric_model`), not the core the FMUs run:
the true plant's acceleration (eqs. 4-5) under the held torque gives ``S'`` at both ends of each step
and the true lumped disturbance (eq. 8); eq. (29)'s right-hand side is evaluated from them. In run A
(matched, frictionless) the lumped disturbance is ``(tau_ex, 0)`` by eq. (7); computing it through eq. (8)
from the measured motion is what lets a defect in the plant's or the observer's code show. The
mismatch between nominal and true models enters run B only.

A claim holds on a sample where the sample meets the claim's premises and the property is true there;
over ``n`` such samples of which ``k`` hold, the one-sided 95 % Clopper-Pearson lower bound on the share
of the box where the claim holds is :func:`clopper_pearson_lower` (``0.05 ** (1/n)`` when ``k = n``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from mwip.core import FALL_ANGLE, TSMC_NDO_GAINS, MwipParams, TsmcNdoGains, external_torque, inertia
from mwip.core.validation import nominal_model
from mwip_cosim.master import CosimError
from mwip_cosim.scenario.box import DEFAULT_BOX, UncertaintyBox, draw_samples

from .claims import FAILS, HOLDS, HOLDS_ON_DOMAIN, INCONCLUSIVE, Claim, Premise
from .lmi import Certificate, certify
from .profiles import Profile
from .simulation import Run, internal_measures, internal_premises, p_norm, theta_w_decays, wheel_horizon
from .symbolic import numeric_model
from .variant import DEFAULTS

#: Run A's horizon [s]: 1.5 times the reaching time eq. (29) gives at t = 0 with tau_tilde = 0, plus 2 s for
#: the observer's transient, within these limits (:func:`horizon_a`); the claims check that it was enough.
HORIZON_A_LIMITS = (5.0, 40.0)
HORIZON_B = 10.0
STEP = 1e-3
#: The constant ``tau_ex`` of run A [N.m]: the observer's error starts at ``(tau_ex, 0)``.
TAU_EX_RANGE = (-40.0, 40.0)
#: The body's initial rate [rad/s]: the paper starts at rest (0), where the reference v(t) of the cubic
#: (32)-(33) has no slope to match; a body already moving makes the cubic's omega_b(0) terms count (run B, C)
#: and moves S(0) = omega_b(0) + c theta_b(0) of run A. The range of the cubic's data in ``lyapunov_decrease``.
OMEGA_B0_RANGE = (-1.0, 1.0)
#: Relative tolerance of a step's change of ``S`` against the trapezoid rule over the plant's ``S'`` at both
#: ends (its third-order error is 1e-6 to 2e-5 of the step's change here; the defects the check is there for
#: move the change by a share of itself), and of the envelopes.
REL_TOL = 1e-3
#: Relative tolerance of an identity between measured values (S' of the true plant against eq. (29) at the
#: same instant): rounding only.
IDENTITY_TOL = 1e-8
#: Of ``tau_d`` against ``(tau_ex, 0)`` in run A, relative to ``1 + |tau_ex|`` [N.m]: rounding only (eq. 8
#: from the measured motion of the matched, frictionless loop).
CONSTANT_TOL = 1e-6
CONFIDENCE = 0.95
#: A sample's outcome where the claim's premises were not met there.
NOT_APPLICABLE = "not applicable"


def clopper_pearson_lower(k: int, n: int, confidence: float = CONFIDENCE) -> float:
    """One-sided Clopper-Pearson lower confidence bound on a share, from ``k`` successes in ``n`` trials.

    Parameters
    ----------
    k : int
        Successes (samples where the claim holds).
    n : int
        Trials (samples that meet the claim's premises).
    confidence : float, optional
        Confidence level (default 0.95).

    Returns
    -------
    float
        The bound ``p`` with ``P(Binomial(n, p) >= k) = 1 - confidence``; 0 when ``k = 0``.
    """
    from scipy.stats import beta

    if not 0 <= k <= n or n < 1:
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k = {k}, n = {n}")
    return 0.0 if k == 0 else float(beta.ppf(1.0 - confidence, k, n - k + 1))


def box_ranges(box: UncertaintyBox) -> dict[str, tuple[str, float, float, str]]:
    """The sampled ranges: the verification's body box, the sweep's ``theta_b(0)``, ``omega_b(0)``, run A's ``tau_ex``.

    Parameters
    ----------
    box : UncertaintyBox
        Body parameters (``verify --box``).

    Returns
    -------
    dict
        ``{name: (FMU variable, low, high, unit)}``, the form of :func:`draw_samples`.
    """
    units = {name: DEFAULT_BOX[name][3] for name in ("mb", "Ib", "l")}
    ranges = {name: (f"plant.{name}", *getattr(box, name), units[name]) for name in ("mb", "Ib", "l")}
    ranges["theta_b0"] = DEFAULT_BOX["theta_b0"]
    ranges["omega_b0"] = ("plant.omega_b0", *OMEGA_B0_RANGE, "rad/s")
    ranges["tau_ex"] = ("plant.tau_ex_amplitude", *TAU_EX_RANGE, "N.m")
    return ranges


def run_parameters(sample: Mapping[str, float], base: Mapping[str, float] | None = None) -> dict[str, dict[str, float]]:
    """The FMU parameters of runs A, B and C for one sample.

    Parameters
    ----------
    sample : mapping
        A value of :func:`draw_samples` over :func:`box_ranges`.
    base : mapping, optional
        FMU parameters under the sample's (a variant's, ``verify --set``): runs B and C keep all of them but
        the sampled ones; run A, matched (the controller's model is the plant) and frictionless with a constant
        ``tau_ex``, sets its own.

    Returns
    -------
    dict
        ``{"A": {...}, "B": {...}, "C": {...}}``, FMU variable to value.
    """
    body = {name: float(sample[name]) for name in ("mb", "Ib", "l")}
    initial = {f"plant.{name}": float(sample[name]) for name in ("theta_b0", "omega_b0")}  # every run's x(0)
    base = dict(base or {})
    # Run A's controller model is the plant itself: the sample's body, and the variant's plant wheel and g.
    wheel = {n: {**DEFAULTS, **base}[f"plant.{n}"] for n in ("mw", "Iw", "r", "g")}
    matched = {f"{c}.{n}": v for c in ("plant", "controller") for n, v in {**body, **wheel}.items()}
    return {
        "A": {
            **base,
            **matched,
            "plant.Dw": 0.0,
            "plant.Db": 0.0,
            **initial,
            # tau_ex = amplitude sin(0 t + pi/2): constant.
            "plant.tau_ex_amplitude": float(sample["tau_ex"]),
            "plant.tau_ex_omega": 0.0,
            "plant.tau_ex_phase": math.pi / 2,
            "controller.Tf": 0.0,
        },
        # The paper's design: the variant's disturbance and controller (the FMUs' start values by default).
        "B": {**base, **{f"plant.{n}": v for n, v in body.items()}, **initial},
        # Theorem 3 without the disturbance: run B with tau_ex = 0, as long as the wheel needs (horizon_c).
        "C": {
            **base,
            **{f"plant.{n}": v for n, v in body.items()},
            **initial,
            "plant.tau_ex_amplitude": 0.0,
        },
    }


def horizon_a(parameters: Mapping[str, float], gains: TsmcNdoGains = TSMC_NDO_GAINS) -> float:
    """Run A's horizon: ``1.5 (|S(0)| - phi) A / k + 2 s`` at ``x(0)`` (eq. 29 with ``tau_tilde = 0``), clipped.

    Parameters
    ----------
    parameters : mapping
        Run A's FMU parameters (``plant.theta_b0``, ``plant.omega_b0`` and the controller's nominal model).
    gains : TsmcNdoGains, optional
        ``c``, ``phi``, ``gamma``, ``d1``, ``d2``.

    Returns
    -------
    float
        The horizon [s], within :data:`HORIZON_A_LIMITS`.
    """
    eq = numeric_model()
    k_hat = inertia(_nominal_of(parameters))
    full = {**DEFAULTS, **parameters}
    tb0 = full["plant.theta_b0"]
    A = float(eq["A"](tb0, k_hat.m11, k_hat.m12, k_hat.m22))
    k = float(eq["k"](tb0, gains.gamma, gains.d1, gains.d2, k_hat.m11, k_hat.m12))
    # S(0) = omega_b(0) + c theta_b(0): v = 0 in run A (eq. 23).
    reach = max(abs(full["plant.omega_b0"] + gains.c * tb0) - gains.phi, 0.0) * A / k
    lo, hi = HORIZON_A_LIMITS
    return round(min(max(1.5 * reach + 2.0, lo), hi), 3)


def horizon_c(parameters: Mapping[str, float]) -> float:
    """Run C's horizon: 5 of the wheel's slowest time constants after 5 s, and 10 s (:func:`wheel_horizon`).

    Parameters
    ----------
    parameters : mapping
        Run C's FMU parameters.

    Returns
    -------
    float
        The horizon [s].
    """
    return wheel_horizon(_plant_of(parameters), 10.0)


def _plant_of(parameters: Mapping[str, float]) -> MwipParams:
    """The plant of a run: its FMU parameters on top of the plant FMU's start values."""
    full = {**DEFAULTS, **parameters}
    return MwipParams(**{n: full[f"plant.{n}"] for n in MwipParams.__dataclass_fields__})


def _nominal_of(parameters: Mapping[str, float]) -> MwipParams:
    """The controller's model of a run: its FMU parameters on top of the controller FMU's start values."""
    full = {**DEFAULTS, **parameters}
    return nominal_model({k.partition(".")[2]: v for k, v in full.items() if k.startswith("controller.")})


def _tau_ex(t: np.ndarray, parameters: Mapping[str, float]) -> np.ndarray:
    """The plant's external torque of eq. (31) at the times ``t``, from a run's FMU parameters."""
    full = {**DEFAULTS, **parameters}
    shape = tuple(full[f"plant.tau_ex_{n}"] for n in ("amplitude", "omega", "phase"))
    return np.array([external_torque(float(x), *shape) for x in t])


def _measure(
    result: Mapping[str, np.ndarray],
    plant: MwipParams,
    nominal: MwipParams,
    tau_ex: float,
    gains: TsmcNdoGains,
) -> dict[str, np.ndarray]:
    """What run A's FMUs did, against the equations of :func:`verification.symbolic.numeric_model`.

    Over ``[t_k, t_k+1)`` the plant holds ``u_k`` and the law used ``tau_d_hat_k``. The true plant's
    acceleration (eqs. 4-5, true constants) under ``u_k + tau_ex`` gives ``S' = theta_b'' + c theta_b'``
    (``v = 0`` in run A) at ``t_k+`` and at ``t_k+1-``, and the true lumped disturbance of eq. (8) at
    ``t_k``; with it, eq. (29)'s right-hand side at ``t_k+``,
    ``-A^-1 (k sgn(S) - (m11^ tau_tilde2 - D2 tau_tilde1))``, is what ``S'`` must equal there.
    """
    eq = numeric_model()
    t = result["time"]
    tb, ww, wb = result["plant.theta_b"], result["plant.omega_w"], result["plant.omega_b"]
    u, S = result["controller.u"], result["controller.S"]
    hat = np.column_stack([result["controller.tau_d1_hat"], result["controller.tau_d2_hat"]])
    k, kh = inertia(plant), inertia(nominal)

    def alpha(i: slice, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return eq["accelerations"](tb[i], wb[i], ww[i], k.m11, k.m12, k.m22, k.Gb, plant.Dw, plant.Db, torque)

    left, right = slice(0, len(t) - 1), slice(1, len(t))
    aw_l, ab_l = alpha(left, u[:-1] + tau_ex)  # eq. (31) with omega = 0, phase pi/2: the constant tau_ex
    _, ab_r = alpha(right, u[:-1] + tau_ex)
    tau_d = np.column_stack(eq["lumped"](tb[left], wb[left], aw_l, ab_l, u[:-1], kh.m11, kh.m12, kh.m22, kh.Gb))
    tilde = tau_d - hat[:-1]
    A = eq["A"](tb, kh.m11, kh.m12, kh.m22)
    constants = (gains.gamma, gains.d1, gains.d2, kh.m11, kh.m12, kh.m22)
    tb_l = tb[left]
    return {
        "Sdot_left": ab_l + gains.c * wb[:-1],
        "Sdot_right": ab_r + gains.c * wb[1:],
        # Eq. (29) at t_k+ outside the layer (sat = sgn): the S' it says.
        "eq29": eq["eq29"](tb_l, np.sign(S[:-1]), tilde[:, 0], tilde[:, 1], *constants),
        # Its largest d|S|/dt whatever sgn(S), for the envelope.
        "eq29_abs_rate": eq["eq29_abs_rate"](tb_l, tilde[:, 0], tilde[:, 1], *constants),
        "gamma_rate": -gains.gamma / A[:-1],
        "a1": (np.abs(tilde[:, 0]) <= gains.d1) & (np.abs(tilde[:, 1]) <= gains.d2),
        "A": A,
        "tilde": tilde,
        "tau_d": tau_d,
    }


def _lyapunov_and_reaching(result: Mapping[str, np.ndarray], m: dict, gains: TsmcNdoGains, A_max: float) -> dict:
    """Run A's measurements: each step against eq. (29), the FMUs' S against the plant, and the reaching time."""
    t, S = result["time"], result["controller.S"]
    h = np.diff(t)
    aS = np.abs(S)
    sgn = np.sign(S[:-1])
    Sdot_l, Sdot_r = m["Sdot_left"], m["Sdot_right"]
    # (i) The FMUs' S against the true plant's motion, every step: the trapezoid of S' at both ends
    # (third-order in h; the held torque makes S' drift over the step, the trapezoid follows it).
    step_scale = 0.5 * h * (np.abs(Sdot_l) + np.abs(Sdot_r)) + 1e-12
    consistency = np.abs(np.diff(S) - 0.5 * h * (Sdot_l + Sdot_r)) / step_scale
    # (ii) Outside the layer at t_k: S' of the true plant there against eq. (29)'s right-hand side, both
    # measured, to rounding (an identity when plant, law and equations agree).
    outside = aS[:-1] > gains.phi
    scale = np.abs(m["eq29"]) + np.abs(Sdot_l) + 1e-12
    eq29_error = np.where(outside, np.abs(Sdot_l - m["eq29"]) / scale, 0.0)
    # (iii) Where Assumption 1 holds there too: V' = S S' <= -gamma A^-1 |S|, i.e. sgn(S) S' <= -gamma / A.
    a1 = m["a1"]
    gamma_margin = np.where(outside & a1, sgn * Sdot_l - m["gamma_rate"], -np.inf)
    judged = outside & a1
    out: dict = {
        "S0": float(S[0]),
        "starts_outside_layer": bool(aS[0] > gains.phi),
        "samples_outside_layer": int(outside.sum()),
        "samples_outside_layer_assumption1": int(judged.sum()),
        "max_rel_step_vs_trapezoid_of_plant_Sdot": float(consistency.max()),
        "max_rel_Sdot_vs_eq29": float(eq29_error.max()),
        # <= 0: V' <= -gamma A^-1 |S| held (A^-1 scale: rad/s2); the largest value over the samples judged.
        "max_Sdot_above_gamma_bound": float(gamma_margin.max()) if judged.any() else None,
        "median_decrease_over_gamma_bound": float(np.median((sgn * Sdot_l)[judged] / m["gamma_rate"][judged]))
        if judged.any()
        else None,
    }
    inside = aS <= gains.phi
    i_reach = int(np.argmax(inside)) if inside.any() else None
    out["t_reach"] = float(t[i_reach]) if i_reach is not None else None
    if not out["starts_outside_layer"]:
        return out
    # The envelope of eq. (29), from t = 0 and for any tau_tilde: each step's change of |S| is at most
    # h A^-1 (|m11^ tau_tilde2 - D2 tau_tilde1| - k) plus the held torque's drift of S' over the step.
    zoh = 0.5 * h * np.abs(Sdot_r - Sdot_l)
    envelope = aS[0] + np.concatenate([[0.0], np.cumsum(h * m["eq29_abs_rate"] + zoh)])
    hit = np.flatnonzero(envelope <= gains.phi)
    T_env = float(t[hit[0]]) if hit.size else None
    end = i_reach if i_reach is not None else len(t) - 1
    out.update(
        envelope_reaches_layer_at=T_env,
        # The horizon premise: the run lasts until the surface or its envelope reached the layer.
        horizon_covers_envelope=bool(i_reach is not None or T_env is not None),
        max_abs_S_above_envelope=float((aS[: end + 1] - envelope[: end + 1] - REL_TOL * aS[0]).max()),
        reached_by_envelope=bool(i_reach is not None and (T_env is None or t[i_reach] <= T_env + 2 * h[0])),
        ratio_to_envelope=float(t[i_reach] / T_env) if i_reach is not None and T_env else None,
    )
    # The paper's bounds need Assumption 1: from t1, the first sample after which it holds at every sample
    # until the reaching, A_max (|S(t1)| - phi) / gamma (and the gamma envelope it comes from).
    bad = np.flatnonzero(~a1[:end])
    i1 = int(bad[-1]) + 1 if bad.size else 0
    if i_reach is None or i1 >= i_reach or aS[i1] <= gains.phi:
        out["paper_bound_applicable"] = False
        return out
    global_bound = A_max * (aS[i1] - gains.phi) / gains.gamma
    gamma_env = aS[i1] + np.concatenate([[0.0], np.cumsum((h * m["gamma_rate"])[i1:])])
    gamma_hit = np.flatnonzero(gamma_env <= gains.phi)
    out.update(
        paper_bound_applicable=True,
        t1_assumption1_from=float(t[i1]),
        S_at_t1=float(aS[i1]),
        global_bound_s=float(global_bound),
        gamma_envelope_reaches_layer_at=float(t[i1:][gamma_hit[0]]) if gamma_hit.size else None,
        ratio_to_global_bound=float((t[i_reach] - t[i1]) / global_bound),
        within_global_bound=bool(t[i_reach] - t[i1] <= global_bound),
    )
    return out


def _ultimate(result: Mapping[str, np.ndarray], m: dict, gains: TsmcNdoGains, t_reach: float | None) -> dict:
    """After the layer is reached: |S| <= phi kept, |theta_b| <= phi/c + its decay at rate c from the reaching."""
    t, S, tb = result["time"], result["controller.S"], result["plant.theta_b"]
    if t_reach is None:
        return {"ultimate_applicable": False, "why": "the run never reached the layer"}
    after = t >= t_reach
    # Theorem 2 keeps the layer under Assumption 1: it must hold at every sample after the reaching.
    a1_after = bool(m["a1"][after[:-1]].all())
    layer = gains.phi / gains.c
    tb_r = abs(float(tb[after][0]))
    # S = theta_b' + c theta_b in the layer (v = 0): |theta_b(t)| <= phi/c + (|theta_b(t_r)| - phi/c)+ e^-c(t-t_r).
    envelope = layer + max(tb_r - layer, 0.0) * np.exp(-gains.c * (t[after] - t_reach))
    return {
        "ultimate_applicable": a1_after,
        "why": "" if a1_after else "Assumption 1 fails after the reaching",
        "layer_kept_after_reaching": bool(np.abs(S[after]).max() <= gains.phi * (1 + REL_TOL)),
        "max_abs_S_after_reaching": float(np.abs(S[after]).max()),
        "max_theta_b_over_envelope": float((np.abs(tb[after]) / envelope).max()),
        "abs_theta_b_at_end": float(abs(tb[-1])),
        "phi_over_c": layer,
    }


def _observer(t: np.ndarray, m: dict, cert: Certificate, gains: TsmcNdoGains, tau_ex: float) -> dict:
    """Run A's observer error against the LMI's decay bound, and the time it enters Assumption 1's box.

    Run A is matched and frictionless with a constant ``tau_ex``: ``tau_d = (tau_ex, 0)`` is constant (eq. 7),
    so the error dynamics (11)-(12) are homogeneous and the certificate ``(P, alpha)`` of the run's nominal
    model bounds ``|tau_tilde(t)|_P <= |tau_tilde(0)|_P e^(-alpha t)``. The error is measured: the true lumped
    disturbance (eq. 8, from the plant's acceleration) minus the FMU's estimate. From the bound,
    ``|tau_tilde_i| <= |tau_tilde|_P / sqrt(lambda_min(P)) <= min(d1, d2)`` from
    ``t_A1 = ln(|tau_tilde(0)|_P / (sqrt(lambda_min) min(d1, d2))) / alpha`` on: Assumption 1 must hold from then.
    """
    # The premise, measured: tau_d of eq. (8) from the plant's motion is the constant (tau_ex, 0).
    drift = float(np.abs(m["tau_d"] - np.array([tau_ex, 0.0])).max())
    out: dict = {
        "observer_certified": bool(cert.certified),
        "observer_certificate": cert.message,
        "max_abs_tau_d_minus_constant": drift,
        "tau_d_constant": drift <= CONSTANT_TOL * (1.0 + abs(tau_ex)),
    }
    if not cert.certified:
        return out
    P, alpha = np.array(cert.P), float(cert.alpha)
    tt = t[: len(m["tilde"])] - t[0]
    v = p_norm(P, m["tilde"])
    decay = np.exp(-alpha * tt)
    # Four decades: below, the sampled observer's rounding floor dominates; the run must last that long.
    window = decay > 1e-4
    out.update(observer_alpha=alpha, tau_tilde0_P_norm=float(v[0]), observer_window_covered=bool(not window[-1]))
    if not v[0] > 1e-9 or not out["observer_window_covered"]:
        out["observer_applicable"] = False
        return out
    ratio = v[window][1:] / (v[0] * decay[window][1:])  # from the first step on (1 at t = 0 by construction)
    d = min(gains.d1, gains.d2)
    lam_min = float(np.linalg.eigvalsh(P).min())
    predicted = max(math.log(v[0] / (math.sqrt(lam_min) * d)) / alpha, 0.0) if d > 0 else math.inf
    bad = np.flatnonzero(~m["a1"])
    measured = 0.0 if not bad.size else (float(tt[bad[-1] + 1]) if bad[-1] + 1 < len(tt) else None)
    out.update(
        observer_applicable=True,
        observer_window_s=float(tt[window][-1]),
        max_ratio_to_decay_bound=float(ratio.max()),
        median_ratio_to_decay_bound=float(np.median(ratio)),
        assumption1_predicted_from_s=predicted,
        assumption1_measured_from_s=measured,
    )
    return out


def _accelerations(result: Mapping[str, np.ndarray], plant: MwipParams, tau_ex: np.ndarray) -> dict:
    """The true plant's accelerations at ``t_k+`` and ``t_k+1-`` (eq. 4 of :func:`verification.symbolic.numeric_model`,
    ``u_k`` held) and the states: the signals of :func:`verification.simulation.internal_measures`."""
    eq = numeric_model()
    k = inertia(plant)
    tb, ww, wb, u = (np.asarray(result[n]) for n in ("plant.theta_b", "plant.omega_w", "plant.omega_b", "controller.u"))
    aw, ab = eq["accelerations"](tb, wb, ww, k.m11, k.m12, k.m22, k.Gb, plant.Dw, plant.Db, u + tau_ex)
    # At t_k+1-, the end of each step, under the torque u_k held over it.
    end = slice(1, None)
    _, ab_end = eq["accelerations"](
        tb[end], wb[end], ww[end], k.m11, k.m12, k.m22, k.Gb, plant.Dw, plant.Db, u[:-1] + tau_ex[end]
    )
    return {
        "theta_b": tb,
        "omega_w": ww,
        "omega_b": wb,
        "alpha_w": np.asarray(aw),
        "alpha_b": np.asarray(ab),
        "alpha_b_right": np.asarray(ab_end),
    }


def _run_a(fmus_dir: str, parameters: Mapping[str, float], tau_ex: float, gains: TsmcNdoGains) -> dict:
    from mwip_cosim.scenario import simulate_closed_loop

    horizon = horizon_a(parameters, gains)
    a = simulate_closed_loop(fmus_dir, "tsmc-ndo", stop_time=horizon, step=STEP, parameters=parameters)
    fallen = np.asarray(a["plant.fallen"]).astype(bool)
    # Up to the fall (or the end): a run that fell is judged on what it did while upright.
    n = int(np.argmax(fallen)) if fallen.any() else len(a["time"])
    rec: dict = {
        "completed": bool(a.completed),
        "balanced": not fallen.any(),
        "t_fall": float(a["time"][n]) if fallen.any() else None,
        "message": a.message or "",
        "horizon_s": horizon,
    }
    if n < 3:
        return rec
    cols = {name: np.asarray(a[name])[:n] for name in (*a.names, "time")}
    nominal = _nominal_of(parameters)
    m = _measure(cols, _plant_of(parameters), nominal, tau_ex, gains)
    kh = inertia(nominal)
    rec.update(_lyapunov_and_reaching(cols, m, gains, A_max=kh.m11 * kh.m22))  # A of (17) is largest at cos = 0
    rec.update(_ultimate(cols, m, gains, rec["t_reach"]))
    # The observer's certificate for this run's nominal model, on the upright range the run stays in.
    rec.update(_observer(cols["time"], m, certify(gains.X, math.pi / 2, nominal), gains, tau_ex))
    return rec


def _run_balanced(fmus_dir: str, parameters: Mapping[str, float], horizon: float) -> dict:
    """Runs B and C: the paper's design on the sample's plant; balance, and eq. (30) along the run."""
    from mwip_cosim.scenario import simulate_closed_loop

    b = simulate_closed_loop(fmus_dir, "tsmc-ndo", stop_time=horizon, step=STEP, parameters=parameters)
    t, tb = np.asarray(b["time"]), np.asarray(b["plant.theta_b"])
    fallen = np.asarray(b["plant.fallen"]).astype(bool)
    rec = {
        "completed": bool(b.completed),
        "balanced": bool(b.completed and not fallen.any()),
        "max_abs_theta_b": float(np.abs(tb).max()),
        "abs_theta_b_at_end": float(abs(tb[-1])),
        "t_fall": float(t[np.argmax(fallen)]) if fallen.any() else None,
        "message": b.message or "",
        "horizon_s": horizon,
    }
    if rec["balanced"]:
        plant = _plant_of(parameters)
        # Eq. (31) at the samples: u_k is held over a step, tau_ex is not.
        rec["internal"] = internal_measures(Run(t, _accelerations(b, plant, _tau_ex(t, parameters))), plant)
    return rec


def evaluate_sample(
    fmus_dir: str,
    sample: Mapping[str, float],
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    overrides: Mapping[str, float] | None = None,
    base: Mapping[str, float] | None = None,
) -> dict:
    """Runs A, B and C of one sample through the FMUs (runs in a dask worker when asked): the measurements.

    Parameters
    ----------
    fmus_dir : str
        Directory of the built FMUs.
    sample : mapping
        A value of :func:`draw_samples` over :func:`box_ranges`.
    gains : TsmcNdoGains, optional
        The gains the claims speak of, in eq. (29)'s right-hand side (the FMUs' start values by default).
    overrides : mapping, optional
        FMU parameters set on top of every run's (``{"controller.d1": 0.0}``). Given without the matching
        ``gains``, they plant a law that is not the one the claims check: the tests use it.
    base : mapping, optional
        FMU parameters under the sample's (:func:`run_parameters`): a variant's, with the matching ``gains``.

    Returns
    -------
    dict
        The sample, the parameters of each run, ``A`` (Lyapunov, reaching, ultimate-bound and observer
        measurements), ``B`` (balance, eq. 30) and ``C`` (eq. 30 without ``tau_ex``); a run the master refused
        has ``error`` in place of its measurements.
    """
    parameters = {run: {**values, **(overrides or {})} for run, values in run_parameters(sample, base).items()}
    record: dict = {"sample": dict(sample), "parameters": parameters}
    for name, run in (
        ("A", lambda: _run_a(fmus_dir, parameters["A"], float(sample["tau_ex"]), gains)),
        ("B", lambda: _run_balanced(fmus_dir, parameters["B"], HORIZON_B)),
        ("C", lambda: _run_balanced(fmus_dir, parameters["C"], horizon_c(parameters["C"]))),
    ):
        try:
            record[name] = run()
        except CosimError as exc:  # refused by the master (bad parameters, a missing FMU): a result, shown
            record[name] = {"error": f"CosimError: {exc}"}
    return record


def run_box(
    fmus_dir: str | Path,
    box: UncertaintyBox,
    profile: Profile,
    seed: int,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    overrides: Mapping[str, float] | None = None,
    base: Mapping[str, float] | None = None,
) -> list[dict]:
    """Evaluate every Sobol sample of the box through the FMUs: in this process, or on dask.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    box : UncertaintyBox
        The body parameters' box.
    profile : Profile
        ``box_samples``.
    seed : int
        Seed of the Sobol sequence.
    workers : int, optional
        Run on a ``distributed.LocalCluster`` of this many workers (the ``sweep`` extra); default:
        one after the other in this process.
    progress : callable, optional
        Receives a line per finished sample.
    gains, overrides, base
        As in :func:`evaluate_sample`.

    Returns
    -------
    list of dict
        :func:`evaluate_sample`'s records, in sample order.
    """
    ranges = box_ranges(box)
    samples = draw_samples(profile.box_samples, seed, ranges)
    say = progress or (lambda line: None)
    fmus = str(Path(fmus_dir).resolve())
    if not workers:
        records = []
        for s in samples:
            records.append(evaluate_sample(fmus, s, gains, overrides, base))
            say(f"box sample {len(records)}/{len(samples)} done")
    else:
        from mwip_cosim.extras import SWEEP, require_extra

        require_extra(SWEEP, "sweep", "mwip-cosim verify --workers")
        from distributed import Client, LocalCluster

        # Localhost only, no dashboard: nobody else reaches the scheduler.
        with (
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
            Client(cluster) as client,
        ):
            n = len(samples)
            futures = client.map(
                evaluate_sample, [fmus] * n, samples, [gains] * n, [overrides] * n, [base] * n, pure=False
            )
            records = list(client.gather(futures))
        say(f"box: {len(records)} samples done on {workers} dask workers")
    described = {name: [lo, hi, unit] for name, (_, lo, hi, unit) in ranges.items()}
    return [{**r, "box": described} for r in records]


def _share(k: int, n: int) -> dict:
    return {
        "holds": k,
        "applicable": n,
        "share_lower_bound": clopper_pearson_lower(k, n) if n else None,
        "confidence": CONFIDENCE,
    }


def _box_claim(
    claim_id: str,
    statement: str,
    equation: str,
    records: Sequence[dict],
    applies: Callable[[dict], tuple[bool, str]],
    holds: Callable[[dict], bool],
    evidence: dict,
    premise_name: str,
) -> Claim:
    """The verdict over the box: the samples that meet the premises, how many hold, the Clopper-Pearson bound."""
    n_total = len(records)
    judged, skipped, broken, outcomes = [], [], [], []
    for r in records:
        ok, why = applies(r)
        if not ok:
            skipped.append({"sample": r["sample"].get("sample"), "why": why})
            outcomes.append(NOT_APPLICABLE)
            continue
        judged.append(r)
        if not holds(r):
            broken.append(r)
        outcomes.append(FAILS if broken and broken[-1] is r else HOLDS)
    k, n = len(judged) - len(broken), len(judged)
    share = _share(k, n)
    if n and not broken:
        bound = share["share_lower_bound"]
        where = "the box" if n == n_total else "the part of the box where its premises hold"
        domain = (
            f"through the FMUs: holds on >= {bound:.1%} of {where} ({CONFIDENCE:.0%} confidence, one-sided "
            f"Clopper-Pearson), {k} of {n} Sobol samples"
            + (f"; {len(skipped)} of {n_total} samples did not meet its premises" if skipped else "")
        )
    elif n:
        domain = f"through the FMUs: fails on {len(broken)} of {n} Sobol samples that meet its premises"
    else:
        domain = "none: no sample met its premises"
    verdict = (FAILS if broken else (HOLDS if n == n_total else HOLDS_ON_DOMAIN)) if n else INCONCLUSIVE
    worst = broken[0] if broken else None
    return Claim(
        id=claim_id,
        statement=statement,
        equation=equation,
        verdict=verdict,
        domain=domain,
        examples=n_total,
        evidence={
            **evidence,
            "box_share": share,
            "box": records[0].get("box") if records else None,
            "not_applicable": skipped,
            # Per sample, in sample order: holds, fails, or not applicable (its premises not met).
            "per_sample": outcomes,
        },
        counterexample={"sample": worst["sample"], **{run: worst.get(run) for run in ("A", "B", "C")}}
        if worst
        else None,
        premises=[Premise(premise_name, n > 0, f"{n} of {n_total} samples")],
        reason="" if n else f"premise not met: {premise_name} (0 of {n_total} samples)",
    )


def _run_ok(r: dict, run: str = "A") -> tuple[bool, str]:
    rec = r.get(run) or {"error": f"no run {run} in the record"}
    if "error" in rec:
        return False, f"run {run}: {rec['error']}"
    if not rec["completed"] and rec.get("t_fall") is None:
        return False, f"run {run} stopped: {rec['message']}"
    if "samples_outside_layer" not in rec and run == "A":
        return False, "run A fell within its first steps"
    return True, ""


def _spread(values: list[float]) -> dict | None:
    return {"min": min(values), "median": float(np.median(values)), "max": max(values)} if values else None


def claim_lyapunov_decrease_fmu(records: Sequence[dict]) -> Claim:
    """``V = S^2/2`` decreases as eq. (29) says along the FMUs' closed loop, outside the boundary layer.

    Parameters
    ----------
    records : sequence of dict
        From :func:`run_box`.

    Returns
    -------
    Claim
        The verdict.
    """

    def applies(r: dict) -> tuple[bool, str]:
        ok, why = _run_ok(r)
        if not ok:
            return ok, why
        if not r["A"]["samples_outside_layer_assumption1"]:
            return False, "no sample outside the layer while Assumption 1 held"
        return True, ""

    def holds(r: dict) -> bool:
        a = r["A"]
        return (
            a["max_rel_step_vs_trapezoid_of_plant_Sdot"] <= REL_TOL
            and a["max_rel_Sdot_vs_eq29"] <= IDENTITY_TOL
            and a["max_Sdot_above_gamma_bound"] <= 0
        )

    judged = [r["A"] for r in records if applies(r)[0]]
    return _box_claim(
        "lyapunov_decrease_fmu",
        "Along the FMUs' closed loop (run A: v off, matched model, constant tau_ex), measured with the "
        "equations of verification.symbolic, not the FMUs' code: the controller FMU's S follows the true "
        "plant's S' = theta_b'' + c theta_b' (each step within the trapezoid rule); outside the layer "
        "|S| > phi that S' equals eq. (29)'s right-hand side with the measured tau_tilde; and where "
        "Assumption 1 held, V' = S S' <= -gamma A^-1 |S|",
        "(27)-(29), Theorem 2",
        records,
        applies,
        holds,
        {
            "samples_outside_layer": sum(a["samples_outside_layer"] for a in judged),
            "samples_outside_layer_assumption1": sum(a["samples_outside_layer_assumption1"] for a in judged),
            "max_rel_step_vs_trapezoid_of_plant_Sdot": max(
                (a["max_rel_step_vs_trapezoid_of_plant_Sdot"] for a in judged), default=None
            ),
            "max_rel_Sdot_vs_eq29": max((a["max_rel_Sdot_vs_eq29"] for a in judged), default=None),
            "max_Sdot_above_gamma_bound": max((a["max_Sdot_above_gamma_bound"] for a in judged), default=None),
            "decrease_over_gamma_bound": _spread(
                [a["median_decrease_over_gamma_bound"] for a in judged if a["median_decrease_over_gamma_bound"]]
            ),
            "tolerances": {"step_vs_trapezoid": REL_TOL, "Sdot_vs_eq29": IDENTITY_TOL},
        },
        "some sample's run A steps outside the layer while Assumption 1 holds",
    )


def claim_reaching_time_fmu(records: Sequence[dict]) -> Claim:
    """The surface reaches the layer no later than eq. (29)'s envelope, through the FMUs.

    Parameters
    ----------
    records : sequence of dict
        From :func:`run_box`.

    Returns
    -------
    Claim
        The verdict.
    """

    def applies(r: dict) -> tuple[bool, str]:
        ok, why = _run_ok(r)
        if not ok:
            return ok, why
        a = r["A"]
        if not a["starts_outside_layer"]:
            return False, f"S(0) = {a['S0']:.3g} starts inside the layer"
        if not a["horizon_covers_envelope"]:
            return False, f"the {a['horizon_s']:g} s run ends before the surface or its eq. (29) envelope reach phi"
        return True, ""

    def holds(r: dict) -> bool:
        a = r["A"]
        paper = not a.get("paper_bound_applicable") or a["within_global_bound"]
        return a["reached_by_envelope"] and a["max_abs_S_above_envelope"] <= 0 and paper

    judged = [r["A"] for r in records if applies(r)[0]]
    with_paper = [a for a in judged if a.get("paper_bound_applicable")]
    return _box_claim(
        "reaching_time_fmu",
        "From S(0) = omega_b(0) + c theta_b(0) outside the layer (run A: the augmenting function off), the FMUs' "
        "|S| stays below eq. (29)'s envelope |S(0)| + int A^-1 (|m11^ tau_tilde2 - D2 tau_tilde1| - k) dt (any "
        "tau_tilde, with the held torque's measured drift) and reaches the layer |S| <= phi no later than it; where "
        "Assumption 1 holds from a t1 to the reaching, also within Theorem 2's A_max (|S(t1)| - phi) / gamma",
        "(26)-(29), Theorem 2",
        records,
        applies,
        holds,
        {
            "ratio_to_envelope": _spread([a["ratio_to_envelope"] for a in judged if a["ratio_to_envelope"]]),
            "ratio_to_global_bound": _spread([a["ratio_to_global_bound"] for a in with_paper]),
            "samples_with_assumption1_before_reaching": len(with_paper),
            "t_reach": _spread([a["t_reach"] for a in judged if a["t_reach"] is not None]),
            "horizon_s": _spread([a["horizon_s"] for a in judged]),
        },
        "some sample starts outside the layer and its run covers the envelope",
    )


def claim_ultimate_boundedness_fmu(records: Sequence[dict], gains: TsmcNdoGains = TSMC_NDO_GAINS) -> Claim:
    """Once reached, the layer is kept and ``|theta_b|`` ends within ``phi/c``, through the FMUs.

    Parameters
    ----------
    records : sequence of dict
        From :func:`run_box`.
    gains : TsmcNdoGains, optional
        ``phi``, ``c``.

    Returns
    -------
    Claim
        The verdict.
    """

    def applies(r: dict) -> tuple[bool, str]:
        ok, why = _run_ok(r)
        if not ok:
            return ok, why
        a = r["A"]
        if not a.get("ultimate_applicable"):
            return False, a.get("why", "")
        return True, ""

    def holds(r: dict) -> bool:
        a = r["A"]
        return a["balanced"] and a["layer_kept_after_reaching"] and a["max_theta_b_over_envelope"] <= 1 + REL_TOL

    judged = [r["A"] for r in records if applies(r)[0]]
    return _box_claim(
        "ultimate_boundedness_fmu",
        "After the FMUs' loop reaches the layer, with Assumption 1 holding from then on, it stays upright and in "
        "the layer, |S| <= phi, and |theta_b| <= phi/c + (|theta_b(t_r)| - phi/c) e^(-c (t - t_r)): ultimate "
        "boundedness within phi/c (run A, v = 0)",
        "(23), (34), Theorem 2",
        records,
        applies,
        holds,
        {
            "phi_over_c": gains.phi / gains.c,
            "max_theta_b_over_envelope": max((a["max_theta_b_over_envelope"] for a in judged), default=None),
            "max_abs_S_after_reaching": max((a["max_abs_S_after_reaching"] for a in judged), default=None),
        },
        "some sample's run A reaches the layer and keeps Assumption 1 after it",
    )


def claim_balance_box(records: Sequence[dict]) -> Claim:
    """The paper's design keeps the MWIP balanced over the box: no fall within run B.

    Parameters
    ----------
    records : sequence of dict
        From :func:`run_box`.

    Returns
    -------
    Claim
        The verdict.
    """

    judged = [r["B"] for r in records if _run_ok(r, "B")[0]]
    return _box_claim(
        "balance_box",
        f"The TSMC-NDO (its nominal model, cubic on) keeps the true plant balanced, |theta_b| < "
        f"{FALL_ANGLE:.3g} rad, for {HORIZON_B:g} s under tau_ex of eq. (31), over the body box and theta_b(0) in "
        "+-20 deg (run B)",
        "Section 4, (31)",
        records,
        lambda r: _run_ok(r, "B"),
        lambda r: r["B"]["balanced"],
        {
            "max_abs_theta_b": _spread([b["max_abs_theta_b"] for b in judged]),
            "abs_theta_b_at_end": _spread([b["abs_theta_b_at_end"] for b in judged]),
            "horizon_s": HORIZON_B,
        },
        "some sample's run B completes or falls (a result either way)",
    )


def claim_observer_convergence_fmu(records: Sequence[dict]) -> Claim:
    """The FMU's observer error decays at the certified rate, and enters Assumption 1's box when the bound says.

    Parameters
    ----------
    records : sequence of dict
        From :func:`run_box`.

    Returns
    -------
    Claim
        The verdict.
    """

    def applies(r: dict) -> tuple[bool, str]:
        ok, why = _run_ok(r)
        if not ok:
            return ok, why
        a = r["A"]
        if not a.get("observer_certified"):
            return False, f"no decay certificate for this nominal model: {a.get('observer_certificate', '')}"
        if not a.get("tau_d_constant"):
            return (
                False,
                f"tau_d is not constant along run A: {a['max_abs_tau_d_minus_constant']:.3g} N.m off (tau_ex, 0)",
            )
        if not a.get("observer_applicable"):
            return False, "tau_tilde(0) = 0, or the run ended before the bound fell four decades"
        return True, ""

    def holds(r: dict) -> bool:
        a = r["A"]
        entered = a["assumption1_measured_from_s"]
        return a["max_ratio_to_decay_bound"] <= 1.0 + REL_TOL and (
            entered is not None and entered <= a["assumption1_predicted_from_s"] + STEP
        )

    judged = [r["A"] for r in records if applies(r)[0]]
    return _box_claim(
        "observer_convergence_fmu",
        "Through the FMUs, with tau_d constant (run A: matched, frictionless, constant tau_ex): the observer "
        "error, the true lumped disturbance of eq. (8) minus the FMU's tau_d_hat, decays as the LMI certificate "
        "(P, alpha) of the run's nominal model says, |tau_tilde(t)|_P <= |tau_tilde(0)|_P e^(-alpha t) (to "
        f"{REL_TOL:g}, over four decades), and Assumption 1 holds from the time that bound gives on",
        "(11)-(12), (14)-(15), Assumption 1 (24)",
        records,
        applies,
        holds,
        {
            "alpha": _spread([a["observer_alpha"] for a in judged]),
            "max_ratio_to_decay_bound": _spread([a["max_ratio_to_decay_bound"] for a in judged]),
            "median_ratio_to_decay_bound": _spread([a["median_ratio_to_decay_bound"] for a in judged]),
            "assumption1_from_s": [
                {"predicted": a["assumption1_predicted_from_s"], "measured": a["assumption1_measured_from_s"]}
                for a in judged
            ],
            "tolerance": REL_TOL,
        },
        "some sample's run A has a certified observer and a non-zero initial error",
    )


def claim_internal_dynamics_fmu(records: Sequence[dict], gains: TsmcNdoGains = TSMC_NDO_GAINS) -> Claim:
    """Theorem 3 through the FMUs: ``theta_w'`` decays without ``tau_ex`` (run C), bounded by eq. (30) in B and C.

    Parameters
    ----------
    records : sequence of dict
        From :func:`run_box`.
    gains : TsmcNdoGains, optional
        ``phi`` and ``c`` (the layer ``theta_b`` settles in).

    Returns
    -------
    Claim
        The verdict.
    """

    def applies(r: dict) -> tuple[bool, str]:
        for run in ("B", "C"):
            ok, why = _run_ok(r, run)
            if not ok:
                return ok, why
            if not r[run]["balanced"]:
                return False, f"run {run} fell at t = {r[run]['t_fall']} s: Theorem 3 is about a balanced loop"
        unmet = [p for p in internal_premises({"C": r["C"]["internal"]}, r["C"]["internal"], gains) if not p.met]
        return (False, f"premise not met: {unmet[0].name} ({unmet[0].detail})") if unmet else (True, "")

    def holds(r: dict) -> bool:
        b, c = r["B"]["internal"], r["C"]["internal"]
        return bool(
            theta_w_decays(c)
            and c["comparison_bound_holds"]
            and b["comparison_bound_holds"]
            and min(b["min_Q"], c["min_Q"]) > 0
        )

    judged = [r for r in records if applies(r)[0]]
    calm = [r["C"]["internal"] for r in judged]
    return _box_claim(
        "internal_dynamics_fmu",
        "Through the FMUs: with tau_ex = 0 (run C) theta_w' decays, within 5 % of its value at 5 s over the last "
        "10 s after 5 of the wheel's time constants Q/Dw, as Theorem 3 says once theta_b, theta_b' -> 0; in runs B "
        "(the paper's tau_ex) and C it stays within the comparison bound of Q theta_w'' + Dw theta_w' = P (30), "
        "Q and P from the true plant's measured motion",
        "(30), Theorem 3",
        records,
        applies,
        holds,
        {
            "run_C_horizon_s": _spread([r["C"]["horizon_s"] for r in judged]),
            "omega_w_last_10s_over_at_5s": _spread(
                [c["max_abs_omega_w_last_10s"] / max(abs(c["omega_w_at_5s"]), 1e-300) for c in calm]
            ),
            "eq30_residual": _spread([c["eq30_residual"] for c in calm]),
            "min_Q": _spread([min(r["B"]["internal"]["min_Q"], r["C"]["internal"]["min_Q"]) for r in judged]),
        },
        "some sample's runs B and C stay balanced and run C settles and lasts 5 time constants",
    )


__all__ = [
    "box_ranges",
    "claim_balance_box",
    "claim_internal_dynamics_fmu",
    "claim_lyapunov_decrease_fmu",
    "claim_observer_convergence_fmu",
    "claim_reaching_time_fmu",
    "claim_ultimate_boundedness_fmu",
    "clopper_pearson_lower",
    "evaluate_sample",
    "horizon_a",
    "horizon_c",
    "run_box",
    "run_parameters",
]
