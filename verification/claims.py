"""A claim of the paper and the verdict on it."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

HOLDS = "holds"
FAILS = "fails"
HOLDS_ON_DOMAIN = "holds-on-domain"
VERDICTS = (HOLDS, FAILS, HOLDS_ON_DOMAIN)


@dataclass
class Claim:
    """One checked claim.

    Attributes
    ----------
    id : str
        Stable identifier, e.g. ``"lyapunov_decrease"``.
    statement : str
        What the paper claims, in words.
    equation : str
        Where: the equation, theorem or assumption of the paper.
    verdict : str
        ``"holds"``, ``"fails"`` or ``"holds-on-domain"``.
    domain : str
        Where the verdict is certified.
    examples : int
        Cases examined (hypothesis examples, simulations, grid points).
    evidence : dict
        The numbers behind the verdict.
    counterexample : dict or None
        A (shrunk) case where the claim fails, if any.
    """

    id: str
    statement: str
    equation: str
    verdict: str
    domain: str
    examples: int
    evidence: dict[str, Any] = field(default_factory=dict)
    counterexample: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"{self.id}: verdict {self.verdict!r} is not one of {VERDICTS}")

    def to_dict(self) -> dict[str, Any]:
        """The JSON form used in ``summary.json``.

        Returns
        -------
        dict
            All fields.
        """
        return asdict(self)
