r"""Theorem 2's Lyapunov decrease, eq. (29): ``S S' <= -gamma A^-1 |S|`` under Assumption 1.

Every example draws a state, a time (before and after ``Tf``), true body
parameters in the box, an external torque and an observer error
``tau_tilde`` inside Assumption 1's box ``[-d1, d1] x [-d2, d2]``. The
estimate ``tau_d_hat`` that produces exactly that error is solved for: the
law (25) is affine in ``tau_d_hat``, the true acceleration (eq. 4) is affine
in ``u``, and the lumped disturbance (eq. 8) is affine in the acceleration, so
``tau_tilde = a + (B - I) tau_d_hat`` and one 2x2 solve gives it. ``S'`` is
then computed from the true plant's ``theta_b''`` under the computed torque,
never from eq. (29).

What is checked
---------------
- ``sgn`` (phi = 0): ``S S' <= -gamma |S| / A`` and ``S S' < 0``.
- ``sat`` outside the boundary layer (``|S| > phi``): the same.
- ``sat`` inside it (``|S| <= phi``), where eq. (29) does not apply:
  ``A S S' <= |S| (k - gamma) - k S^2 / phi``, which makes ``S S' < 0`` for
  ``|S| > phi (k - gamma) / k``: the layer attracts, but ``S = 0`` is not
  reached (the sliding variable settles inside ``|S| <= phi (k - gamma)/k``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from hypothesis import strategies as st

from mwip.core import (
    NOMINAL,
    TRUE,
    TSMC_NDO_GAINS,
    MwipParams,
    TsmcNdoGains,
    accelerations,
    cubic_coefficients,
    inertia,
    lumped_disturbance,
    nominal_body_dynamics,
    reference_trajectory,
    switching_gain,
    tsmc_ndo_torque,
)
from mwip_cosim.scenario.box import UncertaintyBox

from .box import params_in
from .claims import FAILS, HOLDS, Claim
from .profiles import Profile, run_property

Law = Callable[..., tuple[float, float]]


@dataclass(frozen=True)
class Case:
    """One drawn example.

    Attributes
    ----------
    plant : MwipParams
        True parameters.
    theta_b, omega_w : float
        State [rad, rad/s]; ``omega_b`` follows from ``S``.
    S : float
        The sliding variable to test at [rad/s].
    t : float
        Time [s].
    theta0, omega0 : float
        Initial data of the cubic [rad, rad/s].
    tau_ex : float
        External torque [N.m].
    tau_tilde : tuple of float
        Observer error inside Assumption 1 [N.m].
    """

    plant: MwipParams
    theta_b: float
    omega_w: float
    S: float
    t: float
    theta0: float
    omega0: float
    tau_ex: float
    tau_tilde: tuple[float, float]


def _bounded(d: float) -> st.SearchStrategy[float]:
    return st.one_of(st.sampled_from([-d, d]), st.floats(-d, d))


def cases(
    box: UncertaintyBox, gains: TsmcNdoGains, s_range: tuple[float, float], plant: MwipParams = TRUE
) -> st.SearchStrategy[Case]:
    """Examples with ``|S|`` in ``s_range`` (either sign).

    Parameters
    ----------
    box : UncertaintyBox
        True body parameters.
    gains : TsmcNdoGains
        For ``d1``, ``d2`` and ``Tf``.
    s_range : tuple of float
        ``(low, high)`` of ``|S|``.
    plant : MwipParams, optional
        The true plant's wheel, friction and gravity.

    Returns
    -------
    hypothesis strategy of Case
        The draws.
    """
    magnitude = st.floats(*s_range)
    return st.builds(
        Case,
        plant=params_in(box, plant),
        theta_b=st.floats(-1.2, 1.2),
        omega_w=st.floats(-10.0, 10.0),
        S=st.tuples(magnitude, st.sampled_from([1.0, -1.0])).map(lambda x: x[0] * x[1]),
        t=st.floats(0.0, 2.0 * gains.Tf),
        theta0=st.floats(-0.5, 0.5),
        omega0=st.floats(-1.0, 1.0),
        tau_ex=st.floats(-150.0, 150.0),
        # (29) is tight at the corners of Assumption 1's box: draw them often, not only by chance.
        tau_tilde=st.tuples(_bounded(gains.d1), _bounded(gains.d2)),
    )


@dataclass
class Evaluation:
    """What the plant does under the law for one case.

    Attributes
    ----------
    S, S_dot : float
        Sliding variable [rad/s] and its derivative from the true plant [rad/s2].
    A : float
        ``det M^`` of eq. (17).
    k : float
        Switching gain of eq. (26).
    tau_tilde : tuple of float
        The observer error actually produced [N.m].
    residual : float
        Its distance to the drawn error [N.m].
    """

    S: float
    S_dot: float
    A: float
    k: float
    tau_tilde: tuple[float, float]
    residual: float


def evaluate(
    case: Case, gains: TsmcNdoGains, law: Law = tsmc_ndo_torque, nominal: MwipParams = NOMINAL
) -> Evaluation | None:
    """Solve for the estimate with the drawn error, apply the law, and measure ``S'`` on the true plant.

    Parameters
    ----------
    case : Case
        The example.
    gains : TsmcNdoGains
        Controller parameters.
    law : callable, optional
        The control law, with the signature of :func:`mwip.core.tsmc_ndo_torque`
        (a planted defect replaces it in the tests).
    nominal : MwipParams, optional
        The controller's model.

    Returns
    -------
    Evaluation or None
        None where the 2x2 system for ``tau_d_hat`` is singular.
    """
    g = gains
    k_hat, k_true = inertia(nominal), inertia(case.plant)
    ref = reference_trajectory(case.t, cubic_coefficients(case.theta0, case.omega0, g.Tf), g.Tf)
    omega_b = case.S - g.c * case.theta_b + ref[1] + g.c * ref[0]

    def tilde(tau_hat: tuple[float, float]) -> tuple[tuple[float, float], float, float]:
        u, S = law(k_hat, case.theta_b, omega_b, ref, tau_hat, g.c, g.gamma, g.d1, g.d2, g.phi)
        aw, ab = accelerations(
            k_true, case.plant.Dw, case.plant.Db, case.theta_b, case.omega_w, omega_b, u + case.tau_ex
        )
        td = lumped_disturbance(k_hat, case.theta_b, omega_b, aw, ab, u)
        return (td[0] - tau_hat[0], td[1] - tau_hat[1]), ab, S

    # tau_tilde(tau_hat) is affine: tau_tilde = a + J tau_hat; J from unit steps.
    scale = 100.0
    a, _, _ = tilde((0.0, 0.0))
    e1, _, _ = tilde((scale, 0.0))
    e2, _, _ = tilde((0.0, scale))
    J = ((e1[0] - a[0]) / scale, (e2[0] - a[0]) / scale, (e1[1] - a[1]) / scale, (e2[1] - a[1]) / scale)
    det = J[0] * J[3] - J[1] * J[2]
    if abs(det) < 1e-9:
        return None
    r1, r2 = case.tau_tilde[0] - a[0], case.tau_tilde[1] - a[1]
    tau_hat = ((J[3] * r1 - J[1] * r2) / det, (J[0] * r2 - J[2] * r1) / det)
    achieved, alpha_b, S = tilde(tau_hat)
    S_dot = alpha_b + g.c * omega_b - ref[2] - g.c * ref[1]
    _, D2, A = nominal_body_dynamics(k_hat, case.theta_b, omega_b)
    k = switching_gain(k_hat.m11, D2, g.gamma, g.d1, g.d2)
    residual = max(abs(achieved[0] - case.tau_tilde[0]), abs(achieved[1] - case.tau_tilde[1]))
    return Evaluation(S, S_dot, A, k, achieved, residual)


def decrease_margin(ev: Evaluation, gains: TsmcNdoGains, inside_layer: bool) -> float:
    """How much an evaluation violates the claimed inequality (> 0: violated).

    Parameters
    ----------
    ev : Evaluation
        The measured ``S`` and ``S'``.
    gains : TsmcNdoGains
        ``gamma`` and ``phi``.
    inside_layer : bool
        Check the boundary-layer inequality instead of eq. (29).

    Returns
    -------
    float
        The violation, scaled to ``A S S'`` [kg2.m4.rad2/s3]; also > 0 when
        ``S S' >= 0`` (no decrease) or when the error could not be produced.
    """
    tol = 1e-7 * (1.0 + ev.k * abs(ev.S))
    if ev.residual > 1e-6 * (1.0 + gains.d1 + gains.d2):
        return ev.residual  # the drawn error was not produced: a failure of the test setup
    lhs = ev.A * ev.S * ev.S_dot
    if inside_layer:
        bound = abs(ev.S) * (ev.k - gains.gamma) - ev.k * ev.S * ev.S / gains.phi
    else:
        bound = -gains.gamma * abs(ev.S)
    violation = lhs - bound - tol
    if not inside_layer:
        violation = max(violation, lhs + tol * 1e-3)  # also require a strict decrease, S S' < 0
    return violation


def claim_lyapunov_decrease(
    box: UncertaintyBox,
    profile: Profile,
    seed: int,
    gains: TsmcNdoGains = TSMC_NDO_GAINS,
    law: Law = tsmc_ndo_torque,
    nominal: MwipParams = NOMINAL,
    plant: MwipParams = TRUE,
) -> Claim:
    """Eq. (29) with sgn, with sat outside the boundary layer, and the layer's own inequality inside it.

    Parameters
    ----------
    box : UncertaintyBox
        True body parameters.
    profile : Profile
        Examples per property.
    seed : int
        Hypothesis seed.
    gains : TsmcNdoGains, optional
        Controller parameters (the tests plant gamma <= 0 here).
    law : callable, optional
        The control law (the tests plant a sign error here).
    nominal : MwipParams, optional
        The controller's model.
    plant : MwipParams, optional
        The true plant's wheel, friction and gravity (the body is drawn from the box).

    Returns
    -------
    Claim
        The verdict, with the shrunk counterexample if one is found.
    """
    sgn = replace(gains, phi=0.0)
    variants = {
        "sgn": (sgn, cases(box, gains, (1e-6, 2.0), plant), False),
        "sat_outside_layer": (gains, cases(box, gains, (gains.phi * (1 + 1e-9), 2.0), plant), False),
        "sat_inside_layer": (gains, cases(box, gains, (0.0, gains.phi), plant), True),
    }
    results, skipped = {}, {}
    for i, (name, (g, strategy, inside)) in enumerate(variants.items()):
        count = {"singular": 0}

        def margin(case: Case, g: TsmcNdoGains = g, inside: bool = inside, count: dict = count) -> float | None:
            ev = evaluate(case, g, law, nominal)
            if ev is None:
                count["singular"] += 1
                return None
            return decrease_margin(ev, g, inside)

        results[name] = run_property(strategy, margin, profile, seed + i)
        skipped[name] = count["singular"]
    failed = {name: r for name, r in results.items() if r.counterexample is not None}
    notes = []
    if gains.gamma <= 0.0:
        notes.append("gamma <= 0: the bound (29) is no decrease")
    counterexample = None
    if failed:
        name, r = next(iter(failed.items()))
        c = r.counterexample
        ev = evaluate(c, variants[name][0], law, nominal)
        counterexample = {
            "variant": name,
            "mb": c.plant.mb,
            "Ib": c.plant.Ib,
            "l": c.plant.l,
            "theta_b": c.theta_b,
            "omega_w": c.omega_w,
            "S": c.S,
            "t": c.t,
            "theta0": c.theta0,
            "omega0": c.omega0,
            "tau_ex": c.tau_ex,
            "tau_tilde": list(c.tau_tilde),
            "S_dot": ev.S_dot if ev else None,
            "A_S_Sdot": ev.A * ev.S * ev.S_dot if ev else None,
            "bound": -variants[name][0].gamma * abs(c.S) if ev else None,
        }
    k_hat = inertia(nominal)
    k_upright = switching_gain(k_hat.m11, k_hat.m11 + k_hat.m12, gains.gamma, gains.d1, gains.d2)
    return Claim(
        id="lyapunov_decrease",
        statement="Under Assumption 1, V = S^2/2 decreases: S S' <= -gamma |S| / A < 0 (Theorem 2); "
        "S' from the true plant's acceleration",
        equation="(26)-(29), Theorem 2, Assumption 1 (24)",
        verdict=HOLDS if not failed else FAILS,
        domain=(
            "sgn: every drawn state; sat: |S| > phi. Inside the boundary layer |S| <= phi, eq. (29) does not apply; "
            "what holds there is A S S' <= |S| (k - gamma) - k S^2/phi, a decrease only for "
            "|S| > phi (k - gamma)/k. Drawn: true body in the box, |theta_b| <= 1.2 rad, |omega_w| <= 10 rad/s, "
            "|S| <= 2 rad/s, t in [0, 2 Tf], cubic data |theta0| <= 0.5, |omega0| <= 1, |tau_ex| <= 150 N.m, "
            "tau_tilde in [-d1, d1] x [-d2, d2]"
        ),
        examples=sum(r.examples for r in results.values()),
        evidence={
            "variants": {
                name: {
                    "examples": r.examples,
                    "worst_margin": r.worst,
                    "counterexample_found": r.counterexample is not None,
                    "singular_systems_skipped": skipped[name],
                }
                for name, r in results.items()
            },
            "gamma": gains.gamma,
            "notes": notes,
            "phi": gains.phi,
            "k_upright": k_upright,
            "inside_layer_decrease_for_abs_S_above_upright": gains.phi * (k_upright - gains.gamma) / k_upright,
        },
        counterexample=counterexample,
    )
