"""Hypothesis strategies over the uncertainty box (:mod:`mwip_cosim.scenario.box`)."""

from __future__ import annotations

from hypothesis import strategies as st

from mwip.core import TRUE, MwipParams
from mwip_cosim.scenario.box import BODY, UncertaintyBox, parse_ranges

__all__ = ["BODY", "UncertaintyBox", "params_in", "parse_ranges"]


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
