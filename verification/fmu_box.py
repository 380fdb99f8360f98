r"""Closed-loop claims through the FMUs, over the uncertainty box, with Clopper-Pearson bounds.

Each point of a scrambled Sobol sample (:func:`mwip_cosim.scenario.box.draw_samples`, the sweep's
sampler) over the body parameters of the verification's box, ``theta_b(0)`` and a constant ``tau_ex``
is co-simulated twice by the project's master on the FMU files of the build, the code the FMUs run:

- **run A**, *matched, augmenting function off*: plant and controller share the sample's body
  parameters, the plant has no friction, ``tau_ex`` is constant, and ``controller.Tf = 0`` switches
  ``v`` off, so ``S(0) = c theta_b(0)`` starts outside the boundary layer and the loop must reach
  it. Then ``tau_d = (tau_ex, 0)`` is constant (eq. 7); the observer's error decays and Assumption 1
  holds from some ``t1`` on, measured: the setting of Theorem 2.
- **run B**, *the paper's design*: the sample's body on the true plant of Table 2 (friction included)
  under the paper's controller with its nominal model, ``tau_ex`` of eq. (31), the cubic on.

What is measured comes from the FMUs' outputs alone: ``S`` from ``controller.S``, the state from the
plant, and the true lumped disturbance from the true plant's acceleration (eq. 4) through eq. (8) at
the communication points, with the torque the plant held over the step. Nothing is re-typed from
eq. (29): its right-hand side is evaluated from those measurements and compared with the change of
``|S|`` the FMUs produced.

A claim holds on a sample where the sample meets the claim's premises and the property is true there;
over ``n`` such samples of which ``k`` hold, the one-sided 95 % Clopper-Pearson lower bound on the share
of the box where the claim holds is :func:`clopper_pearson_lower` (``0.05 ** (1/n)`` when ``k = n``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from mwip.core import (
    FALL_ANGLE,
    NOMINAL,
    PAPER_DISTURBANCE,
    TRUE,
    TSMC_NDO_GAINS,
    MwipParams,
    TsmcNdoGains,
    accelerations,
    det_mass_matrix,
    external_torque,
    inertia,
    lumped_disturbance,
    mass_matrix,
    switching_gain,
)
from mwip_cosim.scenario.box import DEFAULT_BOX, UncertaintyBox, draw_samples

from .claims import FAILS, HOLDS, HOLDS_ON_DOMAIN, INCONCLUSIVE, Claim, Premise
from .profiles import Profile

#: Run A's horizon [s]: 1.5 times the reaching time eq. (29) gives at t = 0 with tau_tilde = 0, plus 2 s for
#: the observer's transient, within these limits (:func:`horizon_a`); the claims check that it was enough.
HORIZON_A_LIMITS = (5.0, 40.0)
HORIZON_B = 10.0
STEP = 1e-3
#: The constant ``tau_ex`` of run A [N.m]: the observer's error starts at ``(tau_ex, 0)``.
TAU_EX_RANGE = (-40.0, 40.0)
#: Relative tolerance of a step's change of ``|S|`` against eq. (29)'s right-hand side, on top of the held
#: torque's measured drift (rounding and the trapezoid rule's third-order error are far below it; the defects
#: the check is there for move the change by a share of itself).
REL_TOL = 1e-3
CONFIDENCE = 0.95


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
    """The sampled ranges: the verification's body box, the sweep's ``theta_b(0)``, run A's ``tau_ex``.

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
    ranges["tau_ex"] = ("plant.tau_ex_amplitude", *TAU_EX_RANGE, "N.m")
    return ranges


def run_parameters(sample: Mapping[str, float]) -> dict[str, dict[str, float]]:
    """The FMU parameters of runs A and B for one sample.

    Parameters
    ----------
    sample : mapping
        A value of :func:`draw_samples` over :func:`box_ranges`.

    Returns
    -------
    dict
        ``{"A": {...}, "B": {...}}``, FMU variable to value.
    """
    body = {name: float(sample[name]) for name in ("mb", "Ib", "l")}
    matched = {f"plant.{n}": v for n, v in body.items()} | {f"controller.{n}": v for n, v in body.items()}
    amplitude, omega, phase = PAPER_DISTURBANCE
    return {
        "A": {
            **matched,
            "plant.Dw": 0.0,
            "plant.Db": 0.0,
            "plant.theta_b0": float(sample["theta_b0"]),
            # tau_ex = amplitude sin(0 t + pi/2): constant.
            "plant.tau_ex_amplitude": float(sample["tau_ex"]),
            "plant.tau_ex_omega": 0.0,
            "plant.tau_ex_phase": math.pi / 2,
            "controller.Tf": 0.0,
        },
        "B": {
            **{f"plant.{n}": v for n, v in body.items()},
            "plant.theta_b0": float(sample["theta_b0"]),
            "plant.tau_ex_amplitude": amplitude,
            "plant.tau_ex_omega": omega,
            "plant.tau_ex_phase": phase,
        },
    }


def horizon_a(parameters: Mapping[str, float], gains: TsmcNdoGains = TSMC_NDO_GAINS) -> float:
    """Run A's horizon: ``1.5 (|S(0)| - phi) A / k + 2 s`` at ``x(0)`` (eq. 29 with ``tau_tilde = 0``), clipped.

    Parameters
    ----------
    parameters : mapping
        Run A's FMU parameters (``plant.theta_b0`` and the controller's nominal body).
    gains : TsmcNdoGains, optional
        ``c``, ``phi``, ``gamma``, ``d1``, ``d2``.

    Returns
    -------
    float
        The horizon [s], within :data:`HORIZON_A_LIMITS`.
    """
    k_hat = inertia(_nominal_of(parameters))
    cos_b = math.cos(parameters["plant.theta_b0"])
    A = det_mass_matrix(k_hat, cos_b)
    k = switching_gain(k_hat.m11, mass_matrix(k_hat, cos_b)[2], gains.gamma, gains.d1, gains.d2)
    reach = max(abs(gains.c * parameters["plant.theta_b0"]) - gains.phi, 0.0) * A / k
    lo, hi = HORIZON_A_LIMITS
    return round(min(max(1.5 * reach + 2.0, lo), hi), 3)


def _plant_of(parameters: Mapping[str, float], base: MwipParams) -> MwipParams:
    fields = {k.split(".", 1)[1]: v for k, v in parameters.items() if k.startswith("plant.")}
    return base.replace(**{k: v for k, v in fields.items() if k in MwipParams.__dataclass_fields__})


def _nominal_of(parameters: Mapping[str, float]) -> MwipParams:
    fields = {k.split(".", 1)[1]: v for k, v in parameters.items() if k.startswith("controller.")}
    return NOMINAL.replace(**{k: v for k, v in fields.items() if k in MwipParams.__dataclass_fields__})


def _interval_rates(
    result: Mapping[str, np.ndarray],
    plant: MwipParams,
    nominal: MwipParams,
    disturbance: tuple[float, float, float],
    gains: TsmcNdoGains,
) -> dict[str, np.ndarray]:
    """Eq. (29)'s right-hand sides and the measured ``S'`` at both ends of every communication interval.

    Over ``[t_k, t_k+1)`` the plant holds ``u_k`` and the law used ``tau_d_hat_k``. At ``t_k+`` eq. (29) is
    exact: ``S' = -A^-1 (k sat(S/phi) - (m11^ tau_tilde2 - D2 tau_tilde1))`` with ``tau_tilde = tau_d - tau_d_hat``,
    ``tau_d`` the true lumped disturbance (eq. 8) from the true plant's acceleration (eq. 4). Within the step
    the held torque lets ``S'`` drift; the drift is measured, not assumed: ``S'`` at ``t_k+`` and ``t_k+1-``
    from the true plant's acceleration under ``u_k`` (``S' = theta_b'' + c theta_b'`` with ``v = 0``, run A).
    At the right end the estimate in force is still ``tau_d_hat_k``.
    """
    t = result["time"]
    tb, ww, wb = result["plant.theta_b"], result["plant.omega_w"], result["plant.omega_b"]
    u = result["controller.u"]
    hat = np.column_stack([result["controller.tau_d1_hat"], result["controller.tau_d2_hat"]])
    k, k_hat = inertia(plant), inertia(nominal)
    n = len(t)

    def true_response(i: int, torque: float) -> tuple[float, float, float]:
        # The true plant's acceleration (eq. 4) at sample i under the torque, and tau_d through eq. (8).
        aw, ab = accelerations(
            k, plant.Dw, plant.Db, tb[i], ww[i], wb[i], torque + external_torque(float(t[i]), *disturbance)
        )
        return (ab, *lumped_disturbance(k_hat, tb[i], wb[i], aw, ab, torque))

    at_left = np.array([true_response(i, u[i]) for i in range(n - 1)])
    at_right = np.array([true_response(i + 1, u[i]) for i in range(n - 1)])
    left, right = at_left[:, 1:] - hat[:-1], at_right[:, 1:] - hat[:-1]
    cos_b = np.cos(tb)
    A = det_mass_matrix(k_hat, cos_b)  # A of eq. (17): the nominal model, as in the law
    D2 = mass_matrix(k_hat, cos_b)[2]
    gain = switching_gain(k_hat.m11, D2, gains.gamma, gains.d1, gains.d2)

    def rate(tilde: np.ndarray, j: slice) -> np.ndarray:
        # d|S|/dt = -A^-1 (k - sgn(S)(m11^ tau_tilde2 - D2 tau_tilde1)) outside the layer (eq. 29, first line);
        # its largest value whatever sgn(S): -A^-1 (k - |m11^ tau_tilde2 - D2 tau_tilde1|).
        return -(gain[j] - np.abs(k_hat.m11 * tilde[:, 1] - D2[j] * tilde[:, 0])) / A[j]

    return {
        "tight_left": rate(left, slice(0, n - 1)),
        "tight_right": rate(right, slice(1, n)),
        "gamma_left": -gains.gamma / A[:-1],
        "gamma_right": -gains.gamma / A[1:],
        "Sdot_left": at_left[:, 0] + gains.c * wb[:-1],
        "Sdot_right": at_right[:, 0] + gains.c * wb[1:],
        "a1_left": (np.abs(left[:, 0]) <= gains.d1) & (np.abs(left[:, 1]) <= gains.d2),
        "a1_right": (np.abs(right[:, 0]) <= gains.d1) & (np.abs(right[:, 1]) <= gains.d2),
        "A": A,
    }


def _lyapunov_and_reaching(result: Mapping[str, np.ndarray], rates: dict, gains: TsmcNdoGains, S0: float) -> dict:
    """Run A's measurements: every interval outside the layer against eq. (29), and the reaching time."""
    t, S = result["time"], result["controller.S"]
    h = np.diff(t)
    aS = np.abs(S)
    change = np.diff(aS)  # measured: the controller FMU's S at the communication points
    # Outside the layer at both ends, on one side of S = 0: there sat(S/phi) = sgn(S) and V = S^2/2 is smooth.
    outside = (aS[:-1] > gains.phi) & (aS[1:] > gains.phi) & (np.sign(S[:-1]) == np.sign(S[1:]))
    # The held torque's drift of S' over the step, from the true plant at both ends: the sampled loop's
    # departure from eq. (29), which holds at t_k+ (first order in h; 0.1-0.3 % of the step's change here).
    zoh = 0.5 * h * np.abs(rates["Sdot_right"] - rates["Sdot_left"])
    tight = h * rates["tight_left"]
    gamma = h * rates["gamma_left"]
    tight_excess = np.where(outside, change - tight - zoh - REL_TOL * np.abs(tight), -np.inf)
    a1 = rates["a1_left"]
    gamma_excess = np.where(outside & a1, change - gamma - zoh - REL_TOL * np.abs(gamma), -np.inf)
    # The FMUs' S against the plant's motion: the trapezoid of the measured S' over each step.
    consistency = np.abs(np.diff(S) - 0.5 * h * (rates["Sdot_left"] + rates["Sdot_right"]))
    # Theorem 2's setting from t1 on: Assumption 1 holds at every sample from t1 until the layer is reached.
    inside = aS <= gains.phi
    i_reach = int(np.argmax(inside)) if inside.any() else None
    a1_sample = np.concatenate([rates["a1_left"], rates["a1_right"][-1:]])
    upto = i_reach if i_reach is not None else len(t) - 1
    failing = np.flatnonzero(~a1_sample[: upto + 1])
    i1 = int(failing[-1]) + 1 if failing.size else 0
    m = outside & a1
    out: dict = {
        "S0": float(S0),
        "starts_outside_layer": bool(abs(S0) > gains.phi),
        "intervals_outside_layer": int(outside.sum()),
        "intervals_outside_layer_assumption1": int(m.sum()),
        "max_excess_over_eq29_tight": float(tight_excess.max()) if outside.any() else None,
        "max_excess_over_gamma_bound": float(gamma_excess.max()) if m.any() else None,
        "max_S_change_minus_trapezoid_of_measured_Sdot": float(consistency.max()),
        # How much faster |S| fell than V' <= -gamma A^-1 |S| guarantees (median over the intervals).
        "median_decrease_over_gamma_bound": float(np.median(change[m] / gamma[m])) if m.any() else None,
        "t_reach": float(t[i_reach]) if i_reach is not None else None,
        "t1_assumption1_from": float(t[i1]) if i1 < len(t) else None,
    }
    if i1 >= len(t) or (i_reach is not None and i1 >= i_reach) or aS[i1] <= gains.phi:
        out["reaching_applicable"] = False  # the layer was reached before Assumption 1 held
        return out
    # From t1, eq. (29) bounds the reaching time twice: the tight envelope with the measured tau_tilde (first
    # line, any tau_tilde) and the paper's gamma envelope (second line, Assumption 1). Each reaches phi at a
    # time the run itself gives; the run must reach the layer no later.
    seg = slice(i1, len(t) - 1)
    trapezoid = 0.5 * h * (rates["tight_left"] + rates["tight_right"])
    tight_env = aS[i1] + np.concatenate([[0.0], np.cumsum(trapezoid[seg])])
    gamma_env = aS[i1] + np.concatenate(
        [[0.0], np.cumsum((0.5 * h * (rates["gamma_left"] + rates["gamma_right"]))[seg])]
    )
    t_seg = t[i1:]

    def crossing(env: np.ndarray) -> float | None:
        hit = np.flatnonzero(env <= gains.phi)
        return float(t_seg[hit[0]]) if hit.size else None

    T_tight, T_gamma = crossing(tight_env), crossing(gamma_env)
    out.update(
        reaching_applicable=True,
        S_at_t1=float(aS[i1]),
        tight_bound_t=T_tight,
        gamma_bound_t=T_gamma,
        global_bound_t=float(t[i1] + result["A_max"] * (aS[i1] - gains.phi) / gains.gamma),
        # The horizon premise: the run lasts until it reached the layer or the tight envelope did.
        horizon_covers_tight_bound=bool(i_reach is not None or T_tight is not None),
    )
    if i_reach is not None:
        dt = t[i_reach] - t[i1]
        out["ratio_to_tight_bound"] = dt / (T_tight - t[i1]) if T_tight is not None and T_tight > t[i1] else None
        out["ratio_to_global_bound"] = dt / (out["global_bound_t"] - t[i1])
    else:
        out["ratio_to_tight_bound"] = None
        out["ratio_to_global_bound"] = None
    envelope_excess = aS[i1 : upto + 1] - tight_env[: upto + 1 - i1] - REL_TOL * aS[i1]
    out["max_abs_S_above_tight_envelope"] = float(envelope_excess.max())
    out["reaching_in_time"] = bool(
        i_reach is not None and (T_tight is None or t[i_reach] <= T_tight + 2 * (t[1] - t[0]))
    )
    return out


def _ultimate(result: Mapping[str, np.ndarray], gains: TsmcNdoGains, t_reach: float | None) -> dict:
    """After the layer is reached: |S| <= phi kept, |theta_b| <= phi/c + its decay at rate c from the reaching."""
    t, S, tb = result["time"], result["controller.S"], result["plant.theta_b"]
    if t_reach is None:
        return {"ultimate_applicable": False}
    after = t >= t_reach
    layer = gains.phi / gains.c
    tb_r = abs(float(tb[after][0]))
    # S = theta_b' + c theta_b in the layer (v = 0): |theta_b(t)| <= phi/c + (|theta_b(t_r)| - phi/c)+ e^-c(t-t_r).
    envelope = layer + max(tb_r - layer, 0.0) * np.exp(-gains.c * (t[after] - t_reach))
    return {
        "ultimate_applicable": True,
        "layer_kept_after_reaching": bool(np.abs(S[after]).max() <= gains.phi * (1 + REL_TOL)),
        "max_abs_S_after_reaching": float(np.abs(S[after]).max()),
        "max_theta_b_over_envelope": float((np.abs(tb[after]) / envelope).max()),
        "abs_theta_b_at_end": float(abs(tb[-1])),
        "phi_over_c": layer,
    }


def evaluate_sample(
    fmus_dir: str,
    sample: Mapping[str, float],
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    overrides: Mapping[str, float] | None = None,
) -> dict:
    """Runs A and B of one sample through the FMUs (runs in a dask worker when asked): the measurements.

    Parameters
    ----------
    fmus_dir : str
        Directory of the built FMUs.
    sample : mapping
        A value of :func:`draw_samples` over :func:`box_ranges`.
    gains : TsmcNdoGains, optional
        The gains the claims speak of, in eq. (29)'s right-hand side (the FMUs' start values by default).
    overrides : mapping, optional
        FMU parameters set on top of both runs' (``{"controller.d1": 0.0}``). Given without the matching
        ``gains``, they plant a law that is not the one the claims check: the tests use it.

    Returns
    -------
    dict
        The sample, ``A`` (Lyapunov, reaching and ultimate-bound measurements) and ``B`` (balance).
    """
    from mwip_cosim.scenario import simulate_closed_loop

    parameters = {run: {**values, **(overrides or {})} for run, values in run_parameters(sample).items()}
    record: dict = {"sample": dict(sample), "parameters": parameters}
    try:
        horizon = horizon_a(parameters["A"], gains)
        a = simulate_closed_loop(fmus_dir, "tsmc-ndo", stop_time=horizon, step=STEP, parameters=parameters["A"])
        cols = {name: a[name] for name in (*a.names, "time")}
        plant, nominal = _plant_of(parameters["A"], TRUE), _nominal_of(parameters["A"])
        k_hat = inertia(nominal)
        cols["A_max"] = k_hat.m11 * k_hat.m22  # A = det M of eq. (17) is largest at cos(theta_b) = 0
        fallen = bool(np.asarray(a["plant.fallen"]).astype(bool).any())
        A_rec: dict = {
            "completed": bool(a.completed),
            "balanced": not fallen,
            "message": a.message or "",
            "horizon_s": horizon,
        }
        if a.completed and not fallen:
            rates = _interval_rates(cols, plant, nominal, (float(sample["tau_ex"]), 0.0, math.pi / 2), gains)
            A_rec.update(_lyapunov_and_reaching(cols, rates, gains, float(a["controller.S"][0])))
            A_rec.update(_ultimate(cols, gains, A_rec["t_reach"]))
        record["A"] = A_rec
        b = simulate_closed_loop(fmus_dir, "tsmc-ndo", stop_time=HORIZON_B, step=STEP, parameters=parameters["B"])
        tb = np.asarray(b["plant.theta_b"])
        fallen_b = np.asarray(b["plant.fallen"]).astype(bool)
        record["B"] = {
            "completed": bool(b.completed),
            "balanced": bool(b.completed and not fallen_b.any()),
            "max_abs_theta_b": float(np.abs(tb).max()),
            "abs_theta_b_at_end": float(abs(tb[-1])),
            "t_fall": float(b["time"][np.argmax(fallen_b)]) if fallen_b.any() else None,
            "message": b.message or "",
        }
    except Exception as exc:  # a sample whose run failed is a result, shown with its error
        record["error"] = f"{type(exc).__name__}: {exc}"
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
    gains, overrides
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
            records.append(evaluate_sample(fmus, s, gains, overrides))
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
            futures = client.map(evaluate_sample, [fmus] * n, samples, [gains] * n, [overrides] * n, pure=False)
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
    judged, skipped, broken = [], [], []
    for r in records:
        ok, why = applies(r)
        if not ok:
            skipped.append({"sample": r["sample"].get("sample"), "why": why})
            continue
        judged.append(r)
        if not holds(r):
            broken.append(r)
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
        },
        counterexample={"sample": worst["sample"], "A": worst.get("A"), "B": worst.get("B")} if worst else None,
        premises=[Premise(premise_name, n > 0, f"{n} of {n_total} samples")],
        reason="" if n else f"premise not met: {premise_name} (0 of {n_total} samples)",
    )


def _run_ok(r: dict, run: str = "A") -> tuple[bool, str]:
    if "error" in r:
        return False, r["error"]
    rec = r[run]
    if not rec["completed"]:
        return False, f"run {run} stopped: {rec['message']}"
    if not rec["balanced"]:
        return False, f"run {run} fell"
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
        if not r["A"]["intervals_outside_layer_assumption1"]:
            return False, "no step outside the layer while Assumption 1 held"
        return True, ""

    def holds(r: dict) -> bool:
        a = r["A"]
        return a["max_excess_over_eq29_tight"] <= 0 and a["max_excess_over_gamma_bound"] <= 0

    judged = [r["A"] for r in records if applies(r)[0]]
    return _box_claim(
        "lyapunov_decrease_fmu",
        "Along the FMUs' closed loop outside the layer |S| > phi: each step's change of |S| (V = S^2/2, S from "
        "the controller FMU) is within eq. (29)'s right-hand side evaluated with the measured tau_tilde, and "
        "within V' <= -gamma A^-1 |S| wherever Assumption 1 held (run A: v off, matched model, constant tau_ex)",
        "(27)-(29), Theorem 2",
        records,
        applies,
        holds,
        {
            "intervals_outside_layer": sum(a["intervals_outside_layer"] for a in judged),
            "intervals_outside_layer_assumption1": sum(a["intervals_outside_layer_assumption1"] for a in judged),
            "max_excess_over_eq29_tight": max((a["max_excess_over_eq29_tight"] for a in judged), default=None),
            "max_excess_over_gamma_bound": max((a["max_excess_over_gamma_bound"] for a in judged), default=None),
            "decrease_over_gamma_bound": _spread(
                [a["median_decrease_over_gamma_bound"] for a in judged if a["median_decrease_over_gamma_bound"]]
            ),
            "relative_tolerance": REL_TOL,
        },
        "some sample's run A stays balanced and steps outside the layer while Assumption 1 holds",
    )


def claim_reaching_time_fmu(records: Sequence[dict]) -> Claim:
    """The surface reaches the layer no later than eq. (29)'s envelope, through the FMUs, from ``t1`` on.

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
        if not a.get("reaching_applicable"):
            return False, "the layer was reached before Assumption 1 held"
        if not a["horizon_covers_tight_bound"]:
            return False, f"the {a['horizon_s']:g} s run ends before the surface or its eq. (29) envelope reach phi"
        return True, ""

    def holds(r: dict) -> bool:
        a = r["A"]
        return a["reaching_in_time"] and a["max_abs_S_above_tight_envelope"] <= 0

    judged = [r["A"] for r in records if applies(r)[0]]
    return _box_claim(
        "reaching_time_fmu",
        "From the time t1 when Assumption 1 holds on, the FMUs' |S| stays below eq. (29)'s envelope "
        "|S(t1)| - int A^-1 (k - |m11^ tau_tilde2 - D2 tau_tilde1|) dt and reaches the layer |S| <= phi no later "
        "than it; the gamma bound int gamma A^-1 and the global A_max (|S(t1)| - phi) / gamma are reported "
        "(run A: the augmenting function off, so S(0) = c theta_b(0))",
        "(26)-(29), Theorem 2",
        records,
        applies,
        holds,
        {
            "ratio_to_tight_bound": _spread([a["ratio_to_tight_bound"] for a in judged if a["ratio_to_tight_bound"]]),
            "ratio_to_global_bound": _spread(
                [a["ratio_to_global_bound"] for a in judged if a["ratio_to_global_bound"]]
            ),
            "t_reach": _spread([a["t_reach"] for a in judged if a["t_reach"] is not None]),
            "horizon_s": _spread([a["horizon_s"] for a in judged]),
        },
        "some sample starts outside the layer, keeps Assumption 1 from t1 to the reaching, and its run covers "
        "the envelope",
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
        if a.get("reaching_applicable") is False and a["t_reach"] is None:
            return False, "Assumption 1 never held"
        if not a.get("ultimate_applicable"):
            return False, "the run never reached the layer"
        return True, ""

    def holds(r: dict) -> bool:
        a = r["A"]
        return a["layer_kept_after_reaching"] and a["max_theta_b_over_envelope"] <= 1 + REL_TOL

    judged = [r["A"] for r in records if applies(r)[0]]
    return _box_claim(
        "ultimate_boundedness_fmu",
        "After the FMUs' loop reaches the layer it stays there, |S| <= phi, and |theta_b| <= phi/c + "
        "(|theta_b(t_r)| - phi/c) e^(-c (t - t_r)): ultimate boundedness within phi/c (run A, v = 0)",
        "(23), (34), Theorem 2",
        records,
        applies,
        holds,
        {
            "phi_over_c": gains.phi / gains.c,
            "max_theta_b_over_envelope": max((a["max_theta_b_over_envelope"] for a in judged), default=None),
            "max_abs_S_after_reaching": max((a["max_abs_S_after_reaching"] for a in judged), default=None),
        },
        "some sample's run A reaches the layer",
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

    def applies(r: dict) -> tuple[bool, str]:
        if "error" in r:
            return False, r["error"]
        if not r["B"]["completed"] and r["B"]["t_fall"] is None:
            return False, f"run B stopped: {r['B']['message']}"
        return True, ""

    judged = [r["B"] for r in records if applies(r)[0]]
    return _box_claim(
        "balance_box",
        f"The paper's TSMC-NDO (nominal model of Table 2, cubic on) keeps the true plant balanced, |theta_b| < "
        f"{FALL_ANGLE:.3g} rad, for {HORIZON_B:g} s under tau_ex of eq. (31), over the body box and theta_b(0) in "
        "+-20 deg (run B)",
        "Section 4, (31)",
        records,
        applies,
        lambda r: r["B"]["balanced"],
        {
            "max_abs_theta_b": _spread([b["max_abs_theta_b"] for b in judged]),
            "abs_theta_b_at_end": _spread([b["abs_theta_b_at_end"] for b in judged]),
            "horizon_s": HORIZON_B,
        },
        "some sample's run B completes or falls (a result either way)",
    )


__all__ = [
    "box_ranges",
    "claim_balance_box",
    "claim_lyapunov_decrease_fmu",
    "claim_reaching_time_fmu",
    "claim_ultimate_boundedness_fmu",
    "clopper_pearson_lower",
    "evaluate_sample",
    "run_box",
    "run_parameters",
]
