"""Hypothesis profiles of the verification suite, and a runner that returns counterexamples."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st


@dataclass(frozen=True)
class Profile:
    """How hard the suite tries.

    Attributes
    ----------
    name : str
        ``"quick"``, ``"ci"`` or ``"thorough"``.
    max_examples : int
        Hypothesis examples per property.
    simulations : int
        Random closed-loop simulations per simulation claim.
    box_samples : int
        Sobol samples of the box co-simulated through the FMUs (:mod:`verification.fmu_box`).
    internal_horizon : float
        Shortest length of the runs of ``internal_dynamics`` [s]; a plant whose wheel is slower gets longer
        runs (:func:`verification.simulation.wheel_horizon`: 15 s and 5 of its time constants Q/Dw, one being
        about 12 s for Table 2; the claim checks the 5 time constants as a premise).
    figures : bool
        Draw the report's figures (and the LMI rate curve they plot); the mutation run does without.
    """

    name: str
    max_examples: int
    simulations: int
    box_samples: int
    internal_horizon: float = 120.0
    figures: bool = True


PROFILES = {
    # For the mutation run (verification.mutants), which repeats the whole verification once per mutant.
    "quick": Profile("quick", max_examples=150, simulations=2, box_samples=2, internal_horizon=10.0, figures=False),
    "ci": Profile("ci", max_examples=400, simulations=4, box_samples=16),
    # 128 of 128: the claim holds on >= 97.7 % of the box with 95 % confidence.
    "thorough": Profile("thorough", max_examples=10_000, simulations=24, box_samples=128),
}


def select_profile(name: str | None = None) -> Profile:
    """The profile named, else ``$MWIP_VERIFY_PROFILE``, else ``ci``.

    Parameters
    ----------
    name : str, optional
        A key of :data:`PROFILES`.

    Returns
    -------
    Profile
        The profile.
    """
    name = name or os.environ.get("MWIP_VERIFY_PROFILE", "ci")
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}")
    return PROFILES[name]


@dataclass
class PropertyResult:
    """What a property run found.

    Attributes
    ----------
    examples : int
        Examples tried (including shrinking).
    counterexample : Any
        The shrunk failing example, or None.
    worst : float
        The largest violation margin seen (<= 0 when the property held).
    worst_example : Any
        The example with that margin.
    """

    examples: int
    counterexample: Any
    worst: float
    worst_example: Any


def run_property(
    strategy: st.SearchStrategy,
    margin: Callable[[Any], float | None],
    profile: Profile,
    seed_value: int,
) -> PropertyResult:
    """Search for an example with ``margin(example) > 0`` (a violation), and shrink it.

    Parameters
    ----------
    strategy : hypothesis strategy
        Draws the examples.
    margin : callable
        Returns how much the example violates the property (> 0: violated;
        <= 0: holds, by that much), or None to skip an example that the
        property does not apply to.
    profile : Profile
        ``max_examples``.
    seed_value : int
        Hypothesis seed, so a run is reproducible.

    Returns
    -------
    PropertyResult
        The counterexample (None if none was found) and the worst margin.
    """
    state = {"n": 0, "fail": None, "worst": -float("inf"), "worst_example": None}

    @seed(seed_value)
    @settings(
        max_examples=profile.max_examples,
        deadline=None,
        database=None,
        derandomize=False,
        report_multiple_bugs=False,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
        phases=[Phase.generate, Phase.shrink],
        print_blob=False,
    )
    @given(strategy)
    def prop(example: Any) -> None:
        state["n"] += 1
        m = margin(example)
        if m is None:
            return
        if m > state["worst"]:
            state["worst"], state["worst_example"] = m, example
        if m > 0:
            state["fail"] = example
            raise AssertionError(f"violated by {m}")

    try:
        prop()
        fail = None
    except AssertionError:
        fail = state["fail"]
    return PropertyResult(state["n"], fail, state["worst"], state["worst_example"])
