r"""Claims checked by simulating the closed loop: observer convergence, reaching time, convergence, Theorem 3.

The runs use :class:`mwip_cosim.reference.continuous.ClosedLoop` (the continuous-time
loop built from :mod:`mwip.core`), the sampled in-process loop of the FMUs'
code (:func:`mwip_cosim.reference.inprocess.simulate_inprocess`), or the co-simulated
FMUs. The true lumped
disturbance is always computed from the true plant's acceleration (eq. 4)
through eq. (8), :func:`mwip.core.lumped_disturbance`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mwip.core import (
    FALL_ANGLE,
    NOMINAL,
    PAPER_DISTURBANCE,
    PAPER_INITIAL_STATE,
    TRUE,
    TSMC_NDO_GAINS,
    MwipParams,
    TsmcNdoGains,
    accelerations,
    cubic_coefficients,
    det_mass_matrix,
    external_torque,
    inertia,
    lumped_disturbance,
    mass_matrix,
    switching_gain,
)
from mwip_cosim.reference.continuous import ClosedLoop
from mwip_cosim.scenario import PAPER, Scenario

from .claims import FAILS, HOLDS, Claim, Premise
from .lmi import Certificate, certificate_premises
from .profiles import Profile


@dataclass
class Run:
    """A simulated trajectory with the observer error along it.

    Attributes
    ----------
    t : numpy.ndarray
        Times [s].
    signals : dict of str to numpy.ndarray
        Columns of :data:`mwip_cosim.reference.continuous.COLUMNS`, plus ``tau_d1``,
        ``tau_d2`` (true lumped disturbance), ``tau_tilde1``, ``tau_tilde2``,
        ``alpha_w``, ``alpha_b`` (true accelerations).
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]


def with_disturbance(loop: ClosedLoop, t: np.ndarray, y: np.ndarray) -> Run:
    """Add the true accelerations and lumped disturbance (eqs. 4, 8) to a continuous-time run.

    Parameters
    ----------
    loop : ClosedLoop
        The loop that produced ``y``.
    t : numpy.ndarray
        Times [s].
    y : numpy.ndarray
        States, one row each.

    Returns
    -------
    Run
        The run.
    """
    s = loop.signals(t, y)
    rows = []
    for ti, yi, u in zip(t, y, s["u"]):
        aw, ab = loop.plant_accelerations(float(ti), yi, float(u))
        rows.append((aw, ab, *lumped_disturbance(loop.k_hat, yi[2], yi[3], aw, ab, float(u))))
    rows = np.array(rows)
    s["alpha_w"], s["alpha_b"], s["tau_d1"], s["tau_d2"] = rows.T
    s["tau_tilde1"] = s["tau_d1"] - s["tau_d1_hat"]
    s["tau_tilde2"] = s["tau_d2"] - s["tau_d2_hat"]
    return Run(t, s)


def paper_loop(
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    disturbance: tuple[float, float, float] = PAPER_DISTURBANCE,
    plant: MwipParams = TRUE,
    nominal: MwipParams = NOMINAL,
    x0: tuple[float, float, float, float] = PAPER_INITIAL_STATE,
) -> ClosedLoop:
    """The paper's continuous-time closed loop, the cubic from the initial state.

    Parameters
    ----------
    gains : TsmcNdoGains, optional
        Controller parameters.
    disturbance : tuple of float, optional
        Eq. (31).
    plant : MwipParams, optional
        True parameters.
    nominal : MwipParams, optional
        The controller's model.
    x0 : tuple of float, optional
        The initial state the cubic (33) starts from.

    Returns
    -------
    ClosedLoop
        The loop.
    """
    return ClosedLoop(plant, nominal, gains, tuple(disturbance), cubic_coefficients(x0[2], x0[3], gains.Tf))


def paper_run(
    t_end: float | None = None,
    dt: float | None = None,
    scenario: Scenario = PAPER,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
) -> Run:
    """The paper's scenario in continuous time, with the true disturbance along it.

    Parameters
    ----------
    t_end : float, optional
        End time [s]; default the scenario's.
    dt : float, optional
        Output spacing [s]; default the scenario's step.
    scenario : Scenario, optional
        Plant, model, initial state and disturbance (a variant's, :meth:`verification.variant.Variant.scenario`).
    gains : TsmcNdoGains, optional
        Controller parameters.

    Returns
    -------
    Run
        The run.
    """
    t_end = scenario.stop_time if t_end is None else t_end
    dt = scenario.step if dt is None else dt
    x0 = scenario.initial_state
    loop = paper_loop(gains, scenario.disturbance, scenario.plant, scenario.nominal, x0)
    t = np.linspace(0.0, t_end, round(t_end / dt) + 1)
    y, _, _ = loop.integrate(loop.initial(x0), t)
    return with_disturbance(loop, t[: y.shape[0]], y)


def inprocess_run(
    t_end: float,
    disturbance: tuple[float, float, float] | None = None,
    step: float = PAPER.step,
    scenario: Scenario = PAPER,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    max_substep: float = 1e-3,
) -> Run:
    """The sampled closed loop of the FMUs' code, with the true accelerations at the samples.

    Parameters
    ----------
    t_end : float
        Horizon [s].
    disturbance : tuple of float, optional
        Eq. (31); default the scenario's.
    step : float, optional
        Communication step [s].
    scenario : Scenario, optional
        Plant, model and initial state.
    gains : TsmcNdoGains, optional
        Controller parameters.
    max_substep : float, optional
        The plant's largest RK4 substep [s].

    Returns
    -------
    Run
        ``theta_w, omega_w, theta_b, omega_b, u, alpha_w, alpha_b`` at ``t_k`` (``u_k`` and
        ``tau_ex(t_k)`` in the accelerations of eq. 4).
    """
    from mwip_cosim.reference.inprocess import COLUMNS, simulate_inprocess

    disturbance = scenario.disturbance if disturbance is None else tuple(disturbance)
    out = simulate_inprocess(step, t_end, scenario, gains=gains, max_substep=max_substep, disturbance=disturbance)
    col = {name.split(".")[-1]: out[:, i] for i, name in enumerate(COLUMNS)}
    plant = scenario.plant
    k = inertia(plant)
    t, tb, ww, wb, u = (col[n] for n in ("time", "theta_b", "omega_w", "omega_b", "u"))

    def acc(i: slice, held: np.ndarray) -> np.ndarray:
        return np.array(
            [
                accelerations(k, plant.Dw, plant.Db, *x, uk + external_torque(float(tk), *disturbance))
                for tk, *x, uk in zip(t[i], tb[i], ww[i], wb[i], held)
            ]
        )

    col["alpha_w"], col["alpha_b"] = acc(slice(None), u).T
    # At the end of each step, under the torque held over it.
    col["alpha_b_right"] = acc(slice(1, None), u[:-1])[:, 1]
    return Run(col.pop("time"), col)


def p_norm(P: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``|v|_P = sqrt(v^T P v)`` of each row of ``v`` (the observer error's norm of the LMI certificate).

    Parameters
    ----------
    P : numpy.ndarray
        ``(2, 2)``, positive definite.
    v : numpy.ndarray
        ``(n, 2)``.

    Returns
    -------
    numpy.ndarray
        ``(n,)``.
    """
    return np.sqrt(np.einsum("ij,jk,ik->i", v, P, v))


def claim_observer_convergence(
    cert: Certificate,
    profile: Profile,
    seed: int,
    paper: Run,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    nominal: MwipParams = NOMINAL,
) -> Claim:
    """Observer error decay at the certified rate (constant disturbance) and its ultimate bound (paper's case).

    Parameters
    ----------
    cert : Certificate
        The LMI certificate of the paper's ``X`` (rate ``alpha``, matrix ``P``).
    profile : Profile
        Number of random runs.
    seed : int
        Seed of the random runs.
    paper : Run
        The paper's scenario in continuous time.
    gains : TsmcNdoGains, optional
        The observer gain actually simulated (the tests plant a wrong one here).
    nominal : MwipParams, optional
        The controller's model, also the plant of the constant-disturbance runs (without friction).

    Returns
    -------
    Claim
        The verdict.
    """
    if not cert.certified:
        return Claim(
            id="observer_convergence",
            statement="The observer error decays (constant disturbance) and stays ultimately bounded",
            equation="(11)-(12)",
            verdict=FAILS,
            domain="none: the observer gain has no decay certificate",
            examples=0,
            evidence={"certificate": cert.message},
            counterexample={"X": list(cert.X), "why": cert.message},
            # A certificate missing because the solver was not OPTIMAL, or its P failed the exact check, is
            # no finding against the observer: those premises make the verdict inconclusive.
            premises=certificate_premises(cert),
        )
    P, alpha = np.array(cert.P), cert.alpha
    rng = np.random.default_rng(seed)
    frictionless = nominal  # nominal = true parameters, no friction: tau_d = (tau_ex, 0) is constant (eq. 7)
    decay_runs, worst_ratio, counterexample = [], 0.0, None
    for _ in range(profile.simulations):
        tau_ex = float(rng.uniform(-150, 150))
        x0 = (0.0, float(rng.uniform(-1, 1)), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.5, 0.5)))
        err0 = (float(rng.uniform(-100, 100)), float(rng.uniform(-100, 100)))
        loop = ClosedLoop(
            frictionless, nominal, gains, (tau_ex, 0.0, math.pi / 2), cubic_coefficients(x0[2], x0[3], gains.Tf)
        )
        t = np.linspace(0.0, 1.5, 1501)
        y, _, diverged = loop.integrate(loop.initial(x0, (tau_ex - err0[0], -err0[1])), t)
        t = t[: y.shape[0]]
        run = with_disturbance(loop, t, y)
        tilde = np.column_stack([run.signals["tau_tilde1"], run.signals["tau_tilde2"]])
        v = p_norm(P, tilde)
        ratio = v / (v[0] * np.exp(-alpha * t))
        mask = np.exp(-alpha * t) > 1e-4  # four decades; below, the integrator's error floor dominates
        mask[0] = False  # the ratio is 1 at t = 0 by construction
        worst = float(ratio[mask].max()) if diverged is None else float("inf")
        decay_runs.append({"tau_ex": tau_ex, "x0": list(x0), "tau_tilde0": list(err0), "max_ratio_to_bound": worst})
        if worst > worst_ratio:
            worst_ratio = worst
        if worst > 1.0 + 1e-6 and counterexample is None:
            i = int(np.argmax(np.where(mask, ratio, 0)))
            counterexample = {
                "case": decay_runs[-1],
                "t": float(t[i]),
                "P_norm": float(v[i]),
                "bound": float(v[0] * np.exp(-alpha * t[i])),
            }
    # Paper's time-varying case: d|tau_tilde|_P/dt <= -alpha |tau_tilde|_P + |d tau_d/dt|_P on each smooth piece.
    s, t = paper.signals, paper.t
    tau_d = np.column_stack([s["tau_d1"], s["tau_d2"]])
    tilde = np.column_stack([s["tau_tilde1"], s["tau_tilde2"]])
    v = p_norm(P, tilde)
    ultimate, comparison_ok, worst_excess = 0.0, True, -float("inf")
    Tf = gains.Tf
    for lo, hi in ((0.0, Tf), (Tf, t[-1])):  # tau_d jumps at Tf, where v'' does
        m = (t > lo + 1e-12 if lo > 0 else t >= lo) & (t < hi - 1e-12 if hi < t[-1] else t <= hi)
        if m.sum() < 3:
            continue
        ts, vs = t[m], v[m]
        rate = p_norm(P, np.gradient(tau_d[m], ts, axis=0))
        w = np.empty_like(vs)
        w[0] = vs[0]
        for i in range(1, len(ts)):  # exact for piecewise-linear forcing: w' = -alpha w + rate
            dt = ts[i] - ts[i - 1]
            e = math.exp(-alpha * dt)
            w[i] = w[i - 1] * e + (1 - e) / alpha * max(rate[i - 1], rate[i])
        excess = float(np.max(vs - w * (1 + 1e-3) - 1e-6))
        worst_excess = max(worst_excess, excess)
        comparison_ok &= excess <= 0
        if lo >= Tf and (ts >= lo + 5.0 / alpha).any():
            ultimate = float(rate[ts >= lo + 5.0 / alpha].max()) / alpha
    lam = np.linalg.eigvalsh(P)
    late = t >= Tf + 5.0 / alpha
    measured_late = float(v[late].max()) if late.any() else float("nan")
    late_ok = measured_late <= ultimate * (1 + 1e-3) if late.any() else True
    holds = worst_ratio <= 1.0 + 1e-6 and comparison_ok and late_ok
    # The ultimate bound on |tau_tilde| (Euclidean, from the P-norm) against Assumption 1's box: only a bound
    # within min(d1, d2) guarantees Assumption 1; above it, the bound leaves it open, and what happens is what
    # assumption1_paper_scenario measures.
    ultimate_euclid = ultimate / math.sqrt(lam.min())
    late_tilde = [float(np.abs(tilde[late, i]).max()) if late.any() else float("nan") for i in (0, 1)]
    assumption1_link = {
        "d": [gains.d1, gains.d2],
        "ultimate_bound_euclidean": ultimate_euclid,
        "ultimate_bound_guarantees_assumption1": ultimate_euclid <= min(gains.d1, gains.d2),
        "measured_late_max_abs_tau_tilde": late_tilde,
        "measured_late_violates_assumption1": late_tilde[0] > gains.d1 or late_tilde[1] > gains.d2,
    }
    return Claim(
        id="observer_convergence",
        statement="tau_tilde' = tau_d' - X M^-1 tau_tilde: for a constant tau_d the error decays at least at the "
        "certified rate alpha; for the paper's time-varying tau_d it stays within the ultimate bound "
        "sup |tau_d'|_P / alpha",
        equation="(11)-(12)",
        verdict=HOLDS if holds else FAILS,
        domain=(
            f"constant tau_d: {profile.simulations} random runs, nominal = true parameters, no friction, "
            "|tau_ex| <= 150 N.m, |tau_tilde(0)| <= 100 N.m, 1.5 s each; time-varying: the paper's scenario, "
            f"continuous time, 0-{t[-1]:g} s"
        ),
        examples=profile.simulations + 1,
        evidence={
            "alpha": alpha,
            "P": cert.P,
            "constant_disturbance_max_ratio_to_exp_bound": worst_ratio,
            "constant_disturbance_runs": decay_runs,
            "paper_comparison_bound_holds": comparison_ok,
            "paper_comparison_worst_excess": worst_excess,
            "paper_ultimate_bound_P_norm": ultimate,
            "paper_measured_late_P_norm": measured_late,
            "paper_ultimate_bound_euclidean": ultimate_euclid,
            "paper_measured_late_over_ultimate_bound": measured_late / ultimate if ultimate > 0 else None,
            "ultimate_bound_and_assumption1": assumption1_link,
            "paper_measured_late_max_abs_tau_tilde": [
                float(np.abs(tilde[late, 0]).max()) if late.any() else float("nan"),
                float(np.abs(tilde[late, 1]).max()) if late.any() else float("nan"),
            ],
        },
        counterexample=counterexample,
    )


def _reaching_case(
    name: str,
    x0: tuple[float, float, float, float],
    coefficients: tuple[float, float, float, float],
    plant: MwipParams,
    disturbance: tuple[float, float, float],
    tau_d_hat0: tuple[float, float] | None,
    gains: TsmcNdoGains,
    target: float,
    t_min: float,
    nominal: MwipParams,
) -> dict:
    loop = ClosedLoop(plant, nominal, gains, disturbance, coefficients)
    y0 = loop.initial(x0)
    if tau_d_hat0 is not None:
        y0 = loop.initial(x0, tau_d_hat0)
    S0 = loop.law(0.0, y0)[1]
    k = inertia(nominal)
    A_max = k.m11 * k.m22  # A = det M of eq. (17) is largest at cos(theta_b) = 0
    bound = A_max * max(abs(S0) - target, 0.0) / gains.gamma
    # Long enough to exceed the bound: a case that has not reached the layer by then fails the claim. The
    # run stops at the reaching event, so a long horizon costs nothing when the bound holds.
    t_max = max(t_min, 1.1 * bound)

    def reached(t: float, y: np.ndarray) -> float:
        return abs(loop.law(t, y)[1]) - target if target > 0 else loop.law(t, y)[1]

    reached.terminal = True
    reached.direction = 0
    t = np.linspace(0.0, t_max, round(t_max / 1e-2) + 1)
    y, events, _ = loop.integrate(y0, t, events=[reached])
    n = y.shape[0]
    run = with_disturbance(loop, t[:n], y)
    tilde = np.abs(np.column_stack([run.signals["tau_tilde1"], run.signals["tau_tilde2"]]))
    # Eq. (29) outside the layer: S S' <= -gamma |S| / A, i.e. d|S|/dt <= -gamma / A(theta_b(t)). Integrated
    # along the measured theta_b it bounds |S(t)| <= |S(0)| - gamma int_0^t A^-1 at every t before reaching:
    # an envelope the run itself can break, unlike the global bound, which no 40 s run could exceed.
    A = np.array([det_mass_matrix(k, math.cos(tb)) for tb in run.signals["theta_b"]])
    decrease = np.concatenate([[0.0], np.cumsum(0.5 * (1 / A[1:] + 1 / A[:-1]) * np.diff(run.t))]) * gains.gamma
    envelope = abs(S0) - decrease
    outside = np.abs(run.signals["S"]) > target
    path_excess = float(np.max(np.abs(run.signals["S"])[outside] - envelope[outside])) if outside.any() else 0.0
    # The first line of eq. (29), with the measured observer error: outside the layer (sat = sgn there)
    # d|S|/dt = -A^-1 (k - sgn(S)(m11^ tau_tilde2 - D2 tau_tilde1)) <= -A^-1 (k - |m11^ tau_tilde2 - D2 tau_tilde1|),
    # k of eq. (26) from the gains (the core's one switching_gain), D2 = M21 of eq. (4). Eq. (29) is an identity
    # for any plant once tau_d is the true lumped disturbance (8), so this envelope holds on every run and is
    # nearly tight where tau_tilde ~ 0: a law whose effective gain falls short of k breaks it. What the check
    # measures independently is |S(t)| along the run, from the plant's true response.
    D2 = mass_matrix(k, np.cos(run.signals["theta_b"]))[2]
    gain = switching_gain(k.m11, D2, gains.gamma, gains.d1, gains.d2)
    slack = np.abs(k.m11 * run.signals["tau_tilde2"] - D2 * run.signals["tau_tilde1"])
    rate = (gain - slack) / A
    tight = abs(S0) - np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(run.t))])
    tight_excess = float(np.max(np.abs(run.signals["S"])[outside] - tight[outside])) if outside.any() else 0.0
    t_reach = float(events[0]) if events else None
    return {
        "case": name,
        "switching": "sgn" if gains.phi == 0 else f"sat, phi = {gains.phi:g}",
        "S0": float(S0),
        "target_abs_S": target,
        "starts_outside_layer": bool(abs(S0) > target),
        "horizon": float(t_max),
        "reached": bool(events),
        "t_reach": t_reach,
        "bound": float(bound),
        "ratio_to_bound": t_reach / bound if t_reach is not None and bound > 0 else None,
        # The share of the reduction |S(0)| - target that eq. (29) guarantees by t_r (< 1: faster than guaranteed).
        "guaranteed_share_at_t_reach": float(decrease[-1] / (abs(S0) - target)) if abs(S0) > target else None,
        "max_abs_S_above_path_envelope": path_excess,
        "max_abs_S_above_tight_envelope": tight_excess,
        "t_end": float(run.t[-1]),
        "assumption1_held": bool(tilde[:, 0].max() <= gains.d1 and tilde[:, 1].max() <= gains.d2),
        "sup_abs_tau_tilde": [float(tilde[:, 0].max()), float(tilde[:, 1].max())],
        "_S": run.signals["S"],
        "_t": run.t,
    }


def reaching_cases(
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    plant: MwipParams = TRUE,
    nominal: MwipParams = NOMINAL,
    x0: tuple[float, float, float, float] = PAPER_INITIAL_STATE,
    disturbance: tuple[float, float, float] = PAPER_DISTURBANCE,
) -> list[dict]:
    """Runs from ``S(0) != 0``, each stopped when ``|S| = phi`` (sat) or ``S = 0`` (sgn).

    Parameters
    ----------
    gains : TsmcNdoGains, optional
        Controller parameters; ``phi`` is used for the sat cases.
    plant : MwipParams, optional
        The true plant of the first two cases.
    nominal : MwipParams, optional
        The controller's model, and the plant of the matched case.
    x0 : tuple of float, optional
        The initial state of the first case, and the cubic's start in the second.
    disturbance : tuple of float, optional
        Eq. (31) in the first two cases.

    Returns
    -------
    list of dict
        One record per case (``t_reach``, ``bound``, ``assumption1_held``...).
    """
    off = (0.0, 0.0, 0.0, 0.0)  # the augmenting function switched off: v = 0
    x_paper = x0
    x_5 = (0.0, 0.0, -5 * math.pi / 180, 0.0)
    const = (40.0, 0.0, math.pi / 2)
    out = []
    for switching, g, target in (("sat", gains, gains.phi), ("sgn", replace(gains, phi=0.0), 0.0)):
        # name, x(0), cubic, true plant, tau_ex, tau_d_hat(0) (None: 0)
        cases = (
            ("v off, paper plant and disturbance", x_paper, off, plant, disturbance, None),
            (
                f"cubic from {math.degrees(x_paper[2]):.3g} deg, body at -5 deg",
                x_5,
                cubic_coefficients(x_paper[2], 0.0, g.Tf),
                plant,
                disturbance,
                None,
            ),
            (
                "v off, -20 deg, nominal = true plant, constant tau_ex, exact tau_d_hat(0)",
                (0.0, 0.0, -20 * math.pi / 180, 0.0),
                off,
                nominal,
                const,
                (40.0, 0.0),
            ),
        )
        out += [
            _reaching_case(f"{switching}: {name}", *case, g, target, t_min=40.0, nominal=nominal)
            for name, *case in cases
        ]
    return out


def claim_reaching_time(
    cases: list[dict], gains: TsmcNdoGains = TSMC_NDO_GAINS, nominal: MwipParams = NOMINAL
) -> Claim:
    """Eq. (29)'s reaching bounds against the measured reaching times, on runs that start outside the layer.

    Two bounds follow from ``S S' <= -gamma A^-1 |S|`` (eq. 29) while ``|S| > phi``: along the run, the
    envelope ``|S(t)| <= |S(0)| - gamma int_0^t A(theta_b)^-1 dt``; and, with ``A <= A_max``,
    ``t_r <= A_max (|S(0)| - phi) / gamma``. Each run lasts longer than its bound. A case counts where its
    premises hold (it starts outside the layer and
    Assumption 1 holds along it, as Theorem 2 assumes); the others are reported, not judged.

    Parameters
    ----------
    cases : list of dict
        From :func:`reaching_cases`.
    gains : TsmcNdoGains, optional
        ``gamma``.
    nominal : MwipParams, optional
        The controller's model (``A_max``).

    Returns
    -------
    Claim
        The verdict.
    """
    records = [{k: v for k, v in c.items() if not k.startswith("_")} for c in cases]
    counted = [c for c in records if c["starts_outside_layer"] and c["assumption1_held"]]

    def tol(c: dict) -> float:
        # Of |S|: the trapezoid rule on the 10 ms grid of a smooth rate errs by far less than 1e-3 |S(0)|; the
        # defects the envelopes are there to catch (a gain short of k, a wrong sign) move |S| by a share of |S(0)|.
        return 1e-3 * abs(c["S0"])

    def broken(c: dict) -> bool:
        late = not c["reached"] or c["t_reach"] > c["bound"]
        return late or c["max_abs_S_above_path_envelope"] > tol(c) or c["max_abs_S_above_tight_envelope"] > tol(c)

    def tight_broken(c: dict) -> bool:
        return c["starts_outside_layer"] and c["max_abs_S_above_tight_envelope"] > tol(c)

    # The paper's bounds need Assumption 1 (counted runs); the tight envelope holds on every run.
    bad = [c for c in counted if broken(c)] + [c for c in records if c not in counted and tight_broken(c)]
    also = [c for c in records if c not in counted and broken(c) and not tight_broken(c)]  # outside the premises
    ratios = [c["ratio_to_bound"] for c in counted if c["ratio_to_bound"] is not None]
    shares = [c["guaranteed_share_at_t_reach"] for c in counted if c["guaranteed_share_at_t_reach"] is not None]

    def spread(values: list[float]) -> dict | None:
        return {"min": min(values), "median": float(np.median(values)), "max": max(values)} if values else None

    return Claim(
        id="reaching_time",
        statement="From |S(0)| > phi the surface's layer is reached in finite time, within eq. (29)'s bounds: "
        "|S(t)| <= |S(0)| - int A^-1 (k - |m11^ tau_tilde2 - D2 tau_tilde1|) dt with the measured observer error "
        "(every run), |S(t)| <= |S(0)| - gamma int A^-1 dt, and t_r <= A_max (|S(0)| - phi) / gamma "
        "(|S| = phi with sat; S = 0 with sgn)",
        equation="(29), Theorem 2",
        verdict=HOLDS if not bad else FAILS,
        domain=(
            f"{len(counted)} of {len(records)} runs count (they start outside the layer and keep Assumption 1, as "
            "Theorem 2 assumes): v switched off, or the cubic from mismatched initial data; each run lasts "
            "longer than its bound" + (f"; {len(also)} run(s) outside the premises break a bound" if also else "")
        ),
        examples=len(counted),
        evidence={
            "cases": records,
            "A_max": inertia(nominal).m11 * inertia(nominal).m22,
            "gamma": gains.gamma,
            "ratio_to_bound": spread(ratios),
            "guaranteed_share_at_t_reach": spread(shares),
        },
        counterexample=bad[0] if bad else None,
        premises=[
            Premise(
                "some run starts outside the boundary layer and keeps Assumption 1",
                bool(counted),
                f"{len(counted)} of {len(records)} runs",
            ),
            Premise(
                "every run reaches the layer or lasts longer than its bound",
                all(c["reached"] or c["t_end"] >= c["bound"] for c in records),
                f"longest bound {max(c['bound'] for c in records):.3g} s, shortest unreached run "
                f"{min((c['t_end'] for c in records if not c['reached']), default=float('inf')):.3g} s",
            ),
        ],
    )


def sgn_surface_evidence(
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    step: float = 1e-4,
    t_end: float = 3.0,
    nominal: MwipParams = NOMINAL,
    x0: tuple[float, float, float, float] = PAPER_INITIAL_STATE,
    max_substep: float = 1e-3,
) -> dict:
    """Theorem 2 under its own assumptions: sgn, and an observer error that is exactly zero.

    The nominal frictionless plant without ``tau_ex`` has ``tau_d = 0`` (eq. 7),
    so ``tau_d_hat(0) = 0`` makes ``tau_tilde = 0`` for all time (Assumption 1
    with any ``d``). The sampled loop (:func:`mwip_cosim.reference.inprocess.simulate_inprocess`,
    the FMUs' code) with ``sgn`` keeps ``|S|`` at the chattering level of the
    step, so ``theta_b - v`` and ``theta_b`` after ``Tf`` shrink with it.

    Parameters
    ----------
    gains : TsmcNdoGains, optional
        Controller parameters (``phi`` is set to 0).
    step : float, optional
        Sampling step [s].
    t_end : float, optional
        Horizon [s].
    nominal : MwipParams, optional
        The controller's model, and the plant.
    x0 : tuple of float, optional
        The initial state.
    max_substep : float, optional
        The plant's largest RK4 substep [s].

    Returns
    -------
    dict
        ``max_abs_theta_b_minus_v``, ``max_abs_theta_b_after_Tf``, ``max_abs_S`` and the settings.
    """
    from mwip_cosim.reference.inprocess import COLUMNS, simulate_inprocess

    out = simulate_inprocess(
        step,
        t_end,
        plant=nominal,
        nominal=nominal,
        initial_state=tuple(x0),
        gains=replace(gains, phi=0.0),
        disturbance=(0.0, 0.0, 0.0),
        max_substep=max_substep,
    )
    col = {name: out[:, i] for i, name in enumerate(COLUMNS)}
    t = col["time"]
    return {
        "setting": f"sgn, nominal = true frictionless plant, tau_ex = 0, sampled at h = {step:g} s, 0-{t_end:g} s",
        "max_abs_S": float(np.abs(col["controller.S"]).max()),
        "max_abs_theta_b_minus_v": float(np.abs(col["plant.theta_b"] - col["controller.v"]).max()),
        "max_abs_theta_b_after_Tf": float(np.abs(col["plant.theta_b"][t > gains.Tf]).max()),
    }


def assumption1_run(
    t_end: float = 10.0,
    tau_ex: float = 40.0,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    nominal: MwipParams = NOMINAL,
    x0: tuple[float, float, float, float] = PAPER_INITIAL_STATE,
) -> Run:
    """A run under Theorem 2's own premises: nominal = true frictionless plant, constant ``tau_ex``.

    Then ``tau_d = (tau_ex, 0)`` is constant (eq. 7). The estimate starts ``0.9 d1`` off, inside Assumption 1,
    and the observer's error only decays from there, so Assumption 1 holds along the run; the error pushes
    ``S`` inside the layer, which a law short of its gain, or with the wrong layer width, lets out. From the
    paper's ``theta_b(0)``, with the cubic (32)-(33).

    Parameters
    ----------
    t_end : float, optional
        End time [s].
    tau_ex : float, optional
        The constant external torque [N.m].
    gains : TsmcNdoGains, optional
        The controller (the tests plant defects here).
    nominal : MwipParams, optional
        The controller's model, and the plant.
    x0 : tuple of float, optional
        The initial state.

    Returns
    -------
    Run
        The run, with the true disturbance along it.
    """
    loop = ClosedLoop(nominal, nominal, gains, (tau_ex, 0.0, math.pi / 2), cubic_coefficients(x0[2], x0[3], gains.Tf))
    t = np.linspace(0.0, t_end, round(t_end / 1e-3) + 1)
    y, _, _ = loop.integrate(loop.initial(x0, (tau_ex - 0.9 * gains.d1, 0.0)), t)
    return with_disturbance(loop, t[: y.shape[0]], y)


def _ultimate_bound(run: Run, gains: TsmcNdoGains) -> dict:
    """The ultimate-boundedness property on one run, and the premises Theorem 2 needs for it, measured."""
    s, t = run.signals, run.t
    layer = gains.phi / gains.c
    after = t > gains.Tf
    tilde = np.abs(np.column_stack([s["tau_tilde1"], s["tau_tilde2"]]))
    out = {
        "horizon_s": float(t[-1]),
        "max_abs_S": float(np.abs(s["S"]).max()),
        "max_abs_theta_b_minus_v": float(np.abs(s["theta_b"] - s["v"]).max()),
        # A run that ends before Tf (it fell: the integration stops there) has no "after Tf" to bound.
        "max_abs_theta_b_after_Tf": float(np.abs(s["theta_b"][after]).max()) if after.any() else None,
        "max_abs_theta_b_after_5s": float(np.abs(s["theta_b"][t >= 5.0]).max()) if (t >= 5.0).any() else None,
        "sup_abs_tau_tilde": [float(tilde[:, 0].max()), float(tilde[:, 1].max())],
        "past_Tf": bool(after.any()),
        "balanced": bool(np.abs(s["theta_b"]).max() < FALL_ANGLE),
        "assumption1_held": bool(tilde[:, 0].max() <= gains.d1 and tilde[:, 1].max() <= gains.d2),
    }
    # The property itself, all measured: S starts in the layer (S(0) = 0 by the cubic) and stays there, and
    # then |theta_b - v| <= phi/c (S = e' + c e with e(0) = 0) and |theta_b| <= phi/c after Tf (v = 0 there).
    out["layer_kept"] = out["max_abs_S"] <= gains.phi
    out["bound_met"] = bool(
        out["layer_kept"]
        and out["max_abs_theta_b_minus_v"] <= layer
        and (out["max_abs_theta_b_after_Tf"] is not None and out["max_abs_theta_b_after_Tf"] <= layer)
    )
    out["premises_met"] = out["past_Tf"] and out["balanced"] and out["assumption1_held"]
    return out


def claim_finite_time_convergence(
    paper: Run,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    sgn_evidence: dict | None = None,
    calm: Run | None = None,
    nominal: MwipParams = NOMINAL,
    x0: tuple[float, float, float, float] = PAPER_INITIAL_STATE,
) -> Claim:
    """What is shown of Theorem 2's convergence with sat(S/phi): ultimate boundedness within ``phi / c``.

    The property (the layer ``|S| <= phi`` kept, ``|theta_b - v| <= phi/c``, ``|theta_b| <= phi/c`` after
    ``Tf``) is judged on the runs that meet Theorem 2's premises, measured: the run goes past ``Tf``, the
    loop stays balanced, Assumption 1 holds along it. The paper's own run violates Assumption 1; it is
    reported, not judged.

    Parameters
    ----------
    paper : Run
        The paper's scenario in continuous time.
    gains : TsmcNdoGains, optional
        ``phi``, ``c``, ``d1``, ``d2`` and ``Tf``.
    sgn_evidence : dict, optional
        From :func:`sgn_surface_evidence`: Theorem 2's finite-time convergence itself, with sgn.
    calm : Run, optional
        A run under the premises; default :func:`assumption1_run` with ``gains``, ``nominal`` and ``x0``.
    nominal : MwipParams, optional
        The controller's model, for the default ``calm``.
    x0 : tuple of float, optional
        The initial state, for the default ``calm``.

    Returns
    -------
    Claim
        The verdict.
    """
    calm = assumption1_run(gains=gains, nominal=nominal, x0=x0) if calm is None else calm
    runs = {"assumption1_run": _ultimate_bound(calm, gains), "paper": _ultimate_bound(paper, gains)}
    judged = {name: r for name, r in runs.items() if r["premises_met"]}
    broken = [name for name, r in judged.items() if not r["bound_met"]]
    layer = gains.phi / gains.c
    return Claim(
        id="finite_time_convergence",
        statement="Shown: ultimate boundedness, |theta_b - v| <= phi/c and |theta_b| <= phi/c after Tf, the "
        "layer |S| <= phi being kept (the sat(S/phi) of the paper's simulation). Theorem 2's finite-time "
        "convergence (theta_b = v on S = 0, hence theta_b = 0 after Tf) needs sgn and Assumption 1: its "
        "evidence is below",
        equation="(23), (32), (34), Theorem 2",
        verdict=FAILS if broken else HOLDS,
        domain=(
            f"the runs that meet Theorem 2's premises ({', '.join(judged) or 'none'}): nominal = true frictionless "
            f"plant, constant tau_ex, estimate 0.9 d1 off at t = 0; phi/c = {layer:.4g} rad"
            + (
                ". The paper's run violates Assumption 1 (reported, not judged): there max |theta_b| after Tf = "
                f"{runs['paper']['max_abs_theta_b_after_Tf']:.3e} rad"
                if not runs["paper"]["premises_met"] and runs["paper"]["max_abs_theta_b_after_Tf"] is not None
                else ""
            )
            + (
                f". Sampled sgn with tau_tilde = 0: max |theta_b - v| = {sgn_evidence['max_abs_theta_b_minus_v']:.1e}"
                " rad, the chattering level of the step"
                if sgn_evidence
                else ""
            )
        ),
        examples=len(judged),
        evidence={
            "phi": gains.phi,
            "boundary_layer_bound_phi_over_c": layer,
            "runs": runs,
            "sgn_under_assumption_1": sgn_evidence,
        },
        counterexample={"run": broken[0], **runs[broken[0]]} if broken else None,
        premises=[
            Premise(
                "some run goes past Tf, stays balanced and keeps Assumption 1 (Theorem 2's premises)",
                bool(judged),
                "; ".join(
                    f"{name}: past Tf {r['past_Tf']}, balanced {r['balanced']}, "
                    f"sup |tau_tilde| = {r['sup_abs_tau_tilde'][0]:.3g}, {r['sup_abs_tau_tilde'][1]:.3g}"
                    for name, r in runs.items()
                ),
            )
        ],
    )


def internal_p(run: Run, plant: MwipParams = TRUE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Q`` and ``P`` of eq. (30) along a run: the second row of eq. (3), true parameters.

    ``Q theta_w'' + Dw theta_w' = P`` with ``Q = m11 + m12 cos theta_b`` and
    ``P = -(m22 + m12 cos theta_b) theta_b'' + Gb sin theta_b + m12 theta_b'^2 sin theta_b``.

    Parameters
    ----------
    run : Run
        With the true accelerations: ``alpha_b`` at each sample, and for a sampled loop ``alpha_b_right``, the
        one at the end of each step under the torque held over it (``P`` jumps where the torque does).
    plant : MwipParams, optional
        True parameters.

    Returns
    -------
    Q, P : numpy.ndarray
        At the samples (``P`` under the torque from the sample on).
    P_end : numpy.ndarray
        ``P`` at the end of each step, under the torque held over it (one fewer); ``P[1:]`` when the run has
        no ``alpha_b_right`` (a continuous run, no jumps).
    """
    k = inertia(plant)
    tb, wb, ab = run.signals["theta_b"], run.signals["omega_b"], run.signals["alpha_b"]

    def p_of(tb: np.ndarray, wb: np.ndarray, ab: np.ndarray) -> np.ndarray:
        return -(k.m22 + k.m12 * np.cos(tb)) * ab + k.Gb * np.sin(tb) + k.m12 * wb**2 * np.sin(tb)

    Q = k.m11 + k.m12 * np.cos(tb)
    P = p_of(tb, wb, ab)
    right = run.signals.get("alpha_b_right")
    return Q, P, (P[1:] if right is None else p_of(tb[1:], wb[1:], right))


def internal_measures(run: Run, plant: MwipParams = TRUE) -> dict:
    """Eq. (30) along one run: its residual, the comparison bound on ``|theta_w'|`` from 5 s, and what settles.

    Parameters
    ----------
    run : Run
        With the true accelerations ``alpha_w``, ``alpha_b`` at the samples.
    plant : MwipParams, optional
        True parameters (``Q``, ``P`` of eq. 30 and ``Dw``).

    Returns
    -------
    dict
        ``eq30_residual``, ``omega_w_at_5s``, ``max_abs_omega_w_last_10s``, ``comparison_bound_holds``,
        ``ultimate_bound_sup_P_over_Dw_after_5s``, ``min_Q``, ``decay_rate_Dw_over_max_Q``, ``horizon_s``,
        ``max_abs_theta_b`` and ``max_abs_theta_b_last_10s``.
    """
    Q, P, P_end = internal_p(run, plant)
    # Residual of eq. (30) along the run: an independent check of the decomposition.
    residual = float(np.max(np.abs(Q * run.signals["alpha_w"] + plant.Dw * run.signals["omega_w"] - P)))
    t, w = run.t, np.abs(run.signals["omega_w"])
    start = min(int(np.searchsorted(t, 5.0)), len(t) - 1)
    bound = np.empty(len(t) - start)
    bound[0] = w[start]
    Dw = plant.Dw
    for i in range(1, len(bound)):
        # d|x|/dt <= (|P| - Dw |x|) / Q: per interval, the comparison solution towards p / Dw with the
        # slower Q while it decays and the faster Q while it grows, so it stays an upper bound. Without
        # friction (Dw = 0) it is the limit, |x| growing by at most the integral of |P| / Q. Over a step
        # P is the one under the held torque, at both ends of the step.
        j = start + i
        p = max(abs(P[j - 1]), abs(P_end[j - 1]))
        dt = t[j] - t[j - 1]
        if Dw > 0:
            target = p / Dw
            q = max(Q[j - 1], Q[j]) if bound[i - 1] > target else min(Q[j - 1], Q[j])
            bound[i] = target + (bound[i - 1] - target) * math.exp(-Dw * dt / q)
        else:
            bound[i] = bound[i - 1] + p * dt / min(Q[j - 1], Q[j])
    excess = float(np.max(w[start:] - bound * (1 + 1e-3) - 1e-9))
    last = t >= t[-1] - 10.0
    return {
        "eq30_residual": residual,
        "omega_w_at_5s": float(run.signals["omega_w"][start]),
        "omega_w_at_end": float(run.signals["omega_w"][-1]),
        "horizon_s": float(t[-1]),
        "max_abs_omega_w_last_10s": float(w[last].max()),
        "ultimate_bound_sup_P_over_Dw_after_5s": float(np.abs(P[start:]).max() / Dw) if Dw > 0 else math.inf,
        "comparison_bound_holds": excess <= 0,
        "min_Q": float(Q.min()),
        "decay_rate_Dw_over_max_Q": float(Dw / Q.max()),
        "max_abs_theta_b": float(np.abs(run.signals["theta_b"]).max()),
        "max_abs_theta_b_last_10s": float(np.abs(run.signals["theta_b"][last]).max()),
    }


#: The longest run of a check of Theorem 3 [s]: a wheel with almost no friction is reported, not waited for.
WHEEL_HORIZON_MAX = 300.0


def wheel_horizon(plant: MwipParams, at_least: float) -> float:
    """A horizon for Theorem 3's decay: 5 s, 5 of the wheel's slowest time constants ``max Q / Dw`` (30), 10 s.

    ``Q = m11 + m12 cos(theta_b)`` is at most ``m11 + m12``, so the horizon covers 5 time constants whatever
    the run does (the premise of :func:`internal_premises`), and the last 10 s, where :func:`theta_w_decays`
    looks, begin 5 time constants after the 5 s from which the decay is judged.

    Parameters
    ----------
    plant : MwipParams
        True parameters.
    at_least : float
        The profile's horizon [s].

    Returns
    -------
    float
        The horizon [s], at most :data:`WHEEL_HORIZON_MAX` (without friction, ``at_least``: the premise then fails).
    """
    k = inertia(plant)
    if plant.Dw <= 0:
        return at_least
    return round(min(max(at_least, 15.0 + 5.0 * (k.m11 + abs(k.m12)) / plant.Dw), WHEEL_HORIZON_MAX), 3)


def internal_premises(runs: dict[str, dict], calm: dict, gains: TsmcNdoGains) -> list[Premise]:
    """Theorem 3's premises, measured: the runs balance, ``theta_b`` settles, the calm run is long enough.

    Theorem 3 speaks of a loop that balances: ``theta_b, theta_b' -> 0`` (here: within the boundary layer's
    ``phi/c``). A run that fell, or whose body does not settle, says nothing about the wheel's internal
    dynamics; and the decay of ``theta_w'`` is judged only over 5 of its time constants ``Q/Dw``.

    Parameters
    ----------
    runs : dict of str to dict
        :func:`internal_measures` of each run, by name.
    calm : dict
        The run without ``tau_ex`` among them, where the decay is judged.
    gains : TsmcNdoGains
        ``phi`` and ``c``.

    Returns
    -------
    list of Premise
        Balanced, settled, long enough.
    """
    layer = gains.phi / gains.c
    tilt = max(r["max_abs_theta_b"] for r in runs.values())
    late = max(r["max_abs_theta_b_last_10s"] for r in runs.values())
    rate = calm["decay_rate_Dw_over_max_Q"]
    return [
        Premise(
            "the runs stay balanced (|theta_b| < the fall angle)",
            tilt < FALL_ANGLE,
            f"max |theta_b| = {tilt:.3g} rad, fall at {FALL_ANGLE:.3g} rad",
        ),
        Premise(
            "theta_b settles: within phi/c over the last 10 s of the runs (Theorem 3's hypothesis)",
            late <= layer,
            f"max |theta_b| over the last 10 s = {late:.3g} rad, phi/c = {layer:.3g} rad",
        ),
        Premise(
            "the run without tau_ex covers at least 5 time constants Q/Dw of the wheel (Dw > 0)",
            rate > 0 and calm["horizon_s"] >= 5.0 / rate,
            f"{calm['horizon_s']:g} s against Q/Dw = {1 / rate if rate > 0 else math.inf:.3g} s",
        ),
    ]


def theta_w_decays(calm: dict) -> bool:
    """Theorem 3 without ``tau_ex``: ``|theta_w'|`` over the last 10 s within 5 % of its value at 5 s.

    Parameters
    ----------
    calm : dict
        :func:`internal_measures` of the run without ``tau_ex``.

    Returns
    -------
    bool
        Whether it decayed (an absolute floor of 1e-9 rad/s for a wheel that hardly moved).
    """
    return calm["max_abs_omega_w_last_10s"] <= max(0.05 * abs(calm["omega_w_at_5s"]), 1e-9)


def claim_internal_dynamics(
    paper: Run, calm: Run, plant: MwipParams = TRUE, gains: TsmcNdoGains = TSMC_NDO_GAINS
) -> Claim:
    """Theorem 3: ``theta_w' -> 0`` when the disturbance vanishes; a bound on it under the paper's disturbance.

    Parameters
    ----------
    paper : Run
        The paper's scenario (persistent ``tau_ex``), long enough for the
        wheel's time constant ``Q / Dw`` (about 12 s): 120 s in the report.
    calm : Run
        The same loop with ``tau_ex = 0``.
    plant : MwipParams, optional
        True parameters (``Dw``).
    gains : TsmcNdoGains, optional
        The controller's ``phi`` and ``c``: the layer ``theta_b`` must settle in.

    Returns
    -------
    Claim
        The verdict.
    """
    results = {"tau_ex_zero": internal_measures(calm, plant), "paper": internal_measures(paper, plant)}
    calm_r, paper_r = results["tau_ex_zero"], results["paper"]
    premises = internal_premises(results, calm_r, gains)
    # Without tau_ex, P -> 0, so theta_w' -> 0 at the rate Dw/Q; with it, theta_w' ends inside sup|P|/Dw.
    bounded = paper_r["max_abs_omega_w_last_10s"] <= paper_r["ultimate_bound_sup_P_over_Dw_after_5s"]
    ok = theta_w_decays(calm_r) and bounded and calm_r["comparison_bound_holds"] and paper_r["comparison_bound_holds"]
    ok = ok and paper_r["min_Q"] > 0 and calm_r["min_Q"] > 0
    rate = calm_r["decay_rate_Dw_over_max_Q"]
    return Claim(
        id="internal_dynamics",
        statement="Internal dynamics Q theta_w'' + Dw theta_w' = P(t) with Q > 0, Dw > 0: theta_w' -> 0 once "
        "theta_b, theta_b' -> 0 (Theorem 3)",
        equation="(30), Theorem 3",
        verdict=HOLDS if ok else FAILS,
        domain=(
            f"{calm_r['horizon_s']:g} s runs of the sampled loop (h = 1 ms). tau_ex = 0: theta_w' decays to zero at "
            f"the rate Dw/Q of (30) (time constant about {1 / rate if rate > 0 else math.inf:.0f} s; "
            f"|theta_w'| <= {calm_r['max_abs_omega_w_last_10s']:.2g} rad/s over the last 10 s). Under the paper's "
            "persistent tau_ex it does not vanish; it stays within the comparison bound of (30) and ends within "
            f"the ultimate bound sup |P| / Dw = {paper_r['ultimate_bound_sup_P_over_Dw_after_5s']:.3g} rad/s "
            f"(measured {paper_r['max_abs_omega_w_last_10s']:.2g} rad/s over the last 10 s)"
        ),
        examples=2,
        evidence=results,
        counterexample=None if ok else results,
        premises=premises,
    )


def claim_assumption1_paper_scenario(
    t: np.ndarray, tau_tilde: np.ndarray, theta_b: np.ndarray, gains: TsmcNdoGains = TSMC_NDO_GAINS
) -> Claim:
    """Assumption 1 along the paper's own co-simulated scenario: sup |tau_tilde_i| against d_i, while upright.

    Parameters
    ----------
    t : numpy.ndarray
        Communication points [s].
    tau_tilde : numpy.ndarray
        ``(n, 2)`` observer error from :func:`mwip_cosim.scenario.metrics.sampled_disturbance`.
    theta_b : numpy.ndarray
        The co-simulated body angle: the samples are judged up to a fall (a fallen, frozen body is no
        longer the paper's scenario); a sample that violates Assumption 1 before it is a counterexample.
    gains : TsmcNdoGains, optional
        ``d1``, ``d2``.

    Returns
    -------
    Claim
        The verdict, with ``evidence.sup_abs_tau_tilde = [tau_tilde1, tau_tilde2]``.
    """
    fallen = np.abs(theta_b) >= FALL_ANGLE
    n = int(np.argmax(fallen)) if fallen.any() else len(t)
    t_fall = float(t[n]) if fallen.any() else None
    t, tau_tilde = t[:n], tau_tilde[:n]
    premises = [
        Premise(
            "the co-simulated loop is upright at the samples judged (up to a fall), as in the paper's Fig. 2",
            n > 0,
            f"{n} samples, " + (f"fell at t = {t_fall:.4g} s" if t_fall is not None else "no fall in 0-30 s"),
        )
    ]
    if n == 0:
        return Claim(
            id="assumption1_paper_scenario",
            statement="Assumption 1: |tau_tilde_1| <= d1 and |tau_tilde_2| <= d2 along the paper's own scenario",
            equation=f"(24), Assumption 1, Table 3 (d1 = {gains.d1:g}, d2 = {gains.d2:g})",
            verdict=FAILS,
            domain="none: no upright sample",
            examples=0,
            evidence={"t_fall": t_fall},
            premises=premises,
        )
    sup = [float(np.abs(tau_tilde[:, 0]).max()), float(np.abs(tau_tilde[:, 1]).max())]
    windows = {}
    for start in (0.1, 1.0, 5.0):
        m = t >= start
        if m.any():
            windows[f"after_{start:g}s"] = [float(np.abs(tau_tilde[m, 0]).max()), float(np.abs(tau_tilde[m, 1]).max())]
    holds = sup[0] <= gains.d1 and sup[1] <= gains.d2
    violated = np.abs(tau_tilde[:, 0]) > gains.d1
    violated |= np.abs(tau_tilde[:, 1]) > gains.d2
    i = int(np.argmax(np.abs(tau_tilde).max(axis=1)))
    span = f"0-{t[-1]:.4g} s, up to the fall at {t_fall:.4g} s" if t_fall is not None else f"0-{t[-1]:.4g} s"
    late = windows.get("after_5s")
    return Claim(
        id="assumption1_paper_scenario",
        statement="Assumption 1: |tau_tilde_1| <= d1 and |tau_tilde_2| <= d2 along the paper's own scenario",
        equation=f"(24), Assumption 1, Table 3 (d1 = {gains.d1:g}, d2 = {gains.d2:g})",
        verdict=HOLDS if holds else FAILS,
        domain=(
            f"the paper's scenario co-simulated through the FMUs (h = 1 ms, {span}); tau_d from the true plant's "
            f"acceleration (eqs. 4, 8). The bound is violated at {violated.mean():.1%} of the samples"
            + (
                f", also after the initial transient (sup after 5 s: {late[0]:.3g}, {late[1]:.3g} N.m)"
                if late is not None
                else ""
            )
            if not holds
            else f"the paper's scenario co-simulated through the FMUs (h = 1 ms, {span})"
        ),
        examples=len(t),
        evidence={
            "sup_abs_tau_tilde": sup,
            "d": [gains.d1, gains.d2],
            "sup_abs_tau_tilde_windows": windows,
            "fraction_of_samples_violating": float(violated.mean()),
            "t_fall": t_fall,
        },
        counterexample=None
        if holds
        else {
            "t": float(t[i]),
            "tau_tilde": [float(tau_tilde[i, 0]), float(tau_tilde[i, 1])],
            "d": [gains.d1, gains.d2],
        },
        premises=premises,
    )
