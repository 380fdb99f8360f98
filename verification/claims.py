"""A claim of the paper, the premises it rests on, and the verdict on it.

Four verdicts:

- ``holds``: checked everywhere the claim speaks of (the box, the scenario) and true there;
- ``holds-on-domain``: true on the stated domain only, which is smaller than the claim's;
- ``fails``: a counterexample was found where every premise was met;
- ``inconclusive``: a premise was not met (the loop fell, the solver was not optimal, the horizon was too
  short, no case entered the region the claim is about), so the check says nothing either way.

A claim lists its premises and whether each was met. A verdict of ``holds``, ``holds-on-domain`` or
``fails`` given while a premise is not met is turned into ``inconclusive`` by :class:`Claim` itself,
with the unmet premises as the reason: a check whose premise failed can never read as a finding.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

HOLDS = "holds"
FAILS = "fails"
HOLDS_ON_DOMAIN = "holds-on-domain"
INCONCLUSIVE = "inconclusive"
VERDICTS = (HOLDS, HOLDS_ON_DOMAIN, FAILS, INCONCLUSIVE)


@dataclass(frozen=True)
class Premise:
    """A condition the check of a claim needs before its verdict means anything.

    Attributes
    ----------
    name : str
        What must be true, in words ("the loop stays balanced").
    met : bool
        Whether it was.
    detail : str
        The measurement behind ``met`` ("max |theta_b| = 0.02 rad < pi/2").
    """

    name: str
    met: bool
    detail: str = ""


@dataclass
class Claim:
    """One checked claim.

    Attributes
    ----------
    id : str
        Stable identifier, e.g. ``"lyapunov_decrease"``.
    statement : str
        What the paper claims, in words (or the property actually shown, where it is weaker).
    equation : str
        Where: the equation, theorem or assumption of the paper.
    verdict : str
        One of :data:`VERDICTS`.
    domain : str
        Where the verdict is certified.
    examples : int
        Cases examined (hypothesis examples, simulations, grid points).
    evidence : dict
        The numbers behind the verdict.
    counterexample : dict or None
        A (shrunk) case where the claim fails, if any.
    premises : list of Premise
        What the check rests on, each with whether it was met.
    reason : str
        Why the verdict is ``inconclusive`` (empty otherwise).
    reproduce : str
        The command that reproduces the verdict (set by :func:`verification.verify`).
    """

    id: str
    statement: str
    equation: str
    verdict: str
    domain: str
    examples: int
    evidence: dict[str, Any] = field(default_factory=dict)
    counterexample: dict[str, Any] | None = None
    premises: list[Premise] = field(default_factory=list)
    reason: str = ""
    reproduce: str = ""

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"{self.id}: verdict {self.verdict!r} is not one of {VERDICTS}")
        unmet = [p for p in self.premises if not p.met]
        if unmet and self.verdict != INCONCLUSIVE:
            # The check's outcome is kept as evidence; it is not a verdict.
            self.evidence = {**self.evidence, "verdict_if_premises_held": self.verdict}
            if self.counterexample is not None:  # not a counterexample to the claim while a premise failed
                self.evidence["counterexample_if_premises_held"] = self.counterexample
                self.counterexample = None
            self.verdict = INCONCLUSIVE
            self.reason = "; ".join(
                f"premise not met: {p.name} ({p.detail})" if p.detail else f"premise not met: {p.name}" for p in unmet
            )
        if self.verdict == INCONCLUSIVE and not self.reason:
            raise ValueError(f"{self.id}: an inconclusive verdict needs its reason")

    def to_dict(self) -> dict[str, Any]:
        """The JSON form used in ``summary.json``.

        Returns
        -------
        dict
            All fields; ``premises`` as a list of ``{"name", "met", "detail"}``.
        """
        return asdict(self)
