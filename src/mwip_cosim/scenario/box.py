"""The uncertainty box of the MWIP, and the scrambled Sobol sampler over it.

Two views of one box: :class:`UncertaintyBox`, the body parameters of Table 2 that the
verification samples, and :data:`DEFAULT_BOX`, the FMU parameters the sweep varies; both are
parsed by :func:`parse_ranges` (``--box`` of ``mwip-cosim verify`` and ``mwip-cosim sweep``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mwip.core import NOMINAL, TRUE, MwipParams
from mwip_cosim.master import CosimError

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
    def default(cls, widen: float = 0.2, nominal: MwipParams = NOMINAL, true: MwipParams = TRUE) -> UncertaintyBox:
        """Nominal to true, widened by ``widen`` on each side.

        Parameters
        ----------
        widen : float, optional
            Relative widening (0.2 = 20 %).
        nominal : MwipParams, optional
            The controller's model (Table 2's nominal column by default).
        true : MwipParams, optional
            The plant (Table 2's true column by default).

        Returns
        -------
        UncertaintyBox
            The box.
        """
        ranges = {}
        for name in BODY:
            a, b = sorted((getattr(nominal, name), getattr(true, name)))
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


#: The sampled parameters: (name, FMU variable, low, high, unit). Body parameters between 0.8x the
#: nominal and 1.2x the true value (Table 2); tau_ex of eq. (31); theta_b(0) within +-20 deg.
DEFAULT_BOX: dict[str, tuple[str, float, float, str]] = {
    "mb": ("plant.mb", 0.8 * NOMINAL.mb, 1.2 * TRUE.mb, "kg"),
    "Ib": ("plant.Ib", 0.8 * NOMINAL.Ib, 1.2 * TRUE.Ib, "kg.m2"),
    "l": ("plant.l", 0.8 * NOMINAL.l, 1.2 * TRUE.l, "m"),
    "tau_ex_amplitude": ("plant.tau_ex_amplitude", 0.0, 150.0, "N.m"),
    "tau_ex_omega": ("plant.tau_ex_omega", 0.5, 5.0, "rad/s"),
    "theta_b0": ("plant.theta_b0", -math.radians(20.0), math.radians(20.0), "rad"),
}

CONTROLLER_NAMES = ("tsmc-ndo", "tsmc", "lqr")


def parse_box(text: str) -> dict[str, tuple[str, float, float, str]]:
    """The default box with some ranges replaced: ``"mb=150:400,theta_b0=-0.3:0.3"``.

    Parameters
    ----------
    text : str
        Comma-separated ``name=low:high`` items; names from :data:`DEFAULT_BOX`.

    Returns
    -------
    dict
        The box.

    Raises
    ------
    CosimError
        On an unknown name or a malformed or empty range.
    """
    box = dict(DEFAULT_BOX)
    try:
        ranges = parse_ranges(text, list(box))
    except ValueError as exc:
        raise CosimError(str(exc)) from None
    for name, (lo, hi) in ranges.items():
        ref, _, _, unit = box[name]
        box[name] = (ref, lo, hi, unit)
    return box


def draw_samples(n: int, seed: int, box: Mapping[str, tuple[str, float, float, str]] = DEFAULT_BOX) -> list[dict]:
    """The first ``n`` points of a scrambled Sobol sequence over the box; the same for the same seed.

    Parameters
    ----------
    n : int
        Number of samples.
    seed : int
        Seed of the sequence.
    box : mapping, optional
        ``{name: (FMU variable, low, high, unit)}``.

    Returns
    -------
    list of dict
        ``{"sample": i, name: value, ...}``.
    """
    import warnings

    from scipy.stats import qmc

    if n < 1:
        raise CosimError(f"--samples {n}: need at least 1")
    with warnings.catch_warnings():
        # A scrambled Sobol sequence is balanced at powers of 2; any n is still a valid sample, and the
        # first n points do not depend on n, which is what lets a sweep grow when resumed.
        warnings.simplefilter("ignore", UserWarning)
        unit = qmc.Sobol(d=len(box), scramble=True, seed=seed).random(n)
    lows = np.array([b[1] for b in box.values()])
    highs = np.array([b[2] for b in box.values()])
    values = qmc.scale(unit, lows, highs) if np.all(highs > lows) else lows + unit * (highs - lows)
    return [{"sample": i, **{name: float(v) for name, v in zip(box, row)}} for i, row in enumerate(values)]
