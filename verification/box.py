"""The uncertainty box of the body parameters, and hypothesis strategies over it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from hypothesis import strategies as st

from mwip.core import NOMINAL, TRUE, MwipParams

BODY = ("mb", "Ib", "l")


def parse_ranges(text: str, names: Sequence[str]) -> dict[str, tuple[float, float]]:
    """Parse ``"mb=150:400,l=0.2:0.4"`` into ``{"mb": (150.0, 400.0), ...}``.

    The one parser of ``--box`` for ``mwip-cosim verify`` and ``mwip-cosim sweep``.

    Parameters
    ----------
    text : str
        Comma-separated ``name=low:high`` items.
    names : sequence of str
        The names allowed.

    Returns
    -------
    dict of str to tuple of float
        Finite ``low <= high`` per name given.

    Raises
    ------
    ValueError
        On an unknown name or a malformed or empty range, naming the item.
    """
    ranges = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, eq, span = item.partition("=")
        low, colon, high = span.partition(":")
        if name not in names:
            raise ValueError(f"--box {item!r}: unknown parameter {name!r}; the box has {', '.join(names)}")
        try:
            lo, hi = float(low), float(high)
        except ValueError:
            raise ValueError(f"--box {item!r}: expected {name}=low:high with numbers") from None
        if not (eq and colon and math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"--box {item!r}: expected {name}=low:high with finite numbers")
        if not lo <= hi:
            raise ValueError(f"--box {item!r}: need low <= high")
        ranges[name] = (lo, hi)
    return ranges


@dataclass(frozen=True)
class UncertaintyBox:
    """Ranges of the body parameters; the other parameters are those of Table 2.

    The default is each body parameter between its nominal and its true value,
    widened by 20 %: ``[0.8 min, 1.2 max]``.

    Attributes
    ----------
    mb, Ib, l : tuple of float
        ``(low, high)`` of each [kg, kg.m2, m].
    """

    mb: tuple[float, float]
    Ib: tuple[float, float]
    l: tuple[float, float]  # noqa: E741 - the paper's symbol

    @classmethod
    def default(cls, widen: float = 0.2) -> UncertaintyBox:
        """Nominal to true, widened by ``widen`` on each side.

        Parameters
        ----------
        widen : float, optional
            Relative widening (0.2 = 20 %).

        Returns
        -------
        UncertaintyBox
            The box.
        """
        ranges = {}
        for name in BODY:
            a, b = sorted((getattr(NOMINAL, name), getattr(TRUE, name)))
            ranges[name] = ((1.0 - widen) * a, (1.0 + widen) * b)
        return cls(**ranges)

    @classmethod
    def parse(cls, text: str) -> UncertaintyBox:
        """Parse ``"mb=150:400,l=0.2:0.4"``; unnamed parameters keep the default.

        Parameters
        ----------
        text : str
            Comma-separated ``name=low:high``.

        Returns
        -------
        UncertaintyBox
            The box.
        """
        ranges = {name: getattr(cls.default(), name) for name in BODY}
        for name, (lo, hi) in parse_ranges(text, BODY).items():
            if not lo > 0.0:
                raise ValueError(f"--box {name}={lo!r}:{hi!r}: need 0 < low <= high")
            ranges[name] = (lo, hi)
        return cls(**ranges)

    def as_dict(self) -> dict[str, list[float]]:
        """The ranges as ``{name: [low, high]}``.

        Returns
        -------
        dict
            The ranges.
        """
        return {name: list(getattr(self, name)) for name in BODY}

    def corners(self, base: MwipParams = TRUE) -> list[MwipParams]:
        """The 8 corners of the box, on top of ``base``.

        Parameters
        ----------
        base : MwipParams, optional
            Supplies the parameters outside the box.

        Returns
        -------
        list of MwipParams
            The corners.
        """
        out = []
        for i in range(8):
            values = {name: getattr(self, name)[(i >> j) & 1] for j, name in enumerate(BODY)}
            out.append(base.replace(**values))
        return out


def params_in(box: UncertaintyBox, base: MwipParams = TRUE) -> st.SearchStrategy[MwipParams]:
    """Parameters with the body in ``box`` and the rest from ``base``.

    Parameters
    ----------
    box : UncertaintyBox
        The ranges.
    base : MwipParams, optional
        Supplies wheel, friction and gravity.

    Returns
    -------
    hypothesis strategy of MwipParams
        The draws.
    """
    return st.builds(
        lambda mb, Ib, l: base.replace(mb=mb, Ib=Ib, l=l),  # noqa: E741
        st.floats(*box.mb),
        st.floats(*box.Ib),
        st.floats(*box.l),
    )
