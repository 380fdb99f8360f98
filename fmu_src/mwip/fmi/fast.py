"""The fast paths of fmi2GetReal and fmi2SetReal: typed functions over plain values, compiled with the core.

They hold no FMI logic of their own beyond mapping value references to positions and refusing values
that are not finite: :mod:`.guard` calls them first, and on any exception takes its slow path, which
reads or sets variable by variable and reports what went wrong. No pythonfmu here, so that mypyc
compiles them with :mod:`mwip.core` (:mod:`mwip_cosim.build.accelerate`).
"""

from __future__ import annotations

from collections.abc import Sequence


def finite_sum(values: list[float]) -> bool:
    """True if every value is finite: their sum is (a sum that overflows says False, wrongly but safely).

    Parameters
    ----------
    values : list of float
        The values.

    Returns
    -------
    bool
        ``sum - sum == 0``: False for an inf or a nan among them.
    """
    total = 0.0
    for value in values:
        total += value
    return total - total == 0.0


def read(outputs: tuple[float, ...], index: dict[int, int], vrs: Sequence[int]) -> list[float]:
    """The outputs at the value references ``vrs``.

    Parameters
    ----------
    outputs : tuple of float
        Every output's value, in the order of declaration.
    index : dict of int to int
        Value reference to position in ``outputs``.
    vrs : sequence of int
        The value references asked (the runtime hands a tuple).

    Returns
    -------
    list of float
        The values.

    Raises
    ------
    KeyError
        If a value reference is no output.
    ValueError
        If a value is not finite.
    """
    values = [outputs[index[vr]] for vr in vrs]
    if not finite_sum(values):
        raise ValueError("an output is not finite")
    return values


def write(held: list[float], index: dict[int, int], vrs: Sequence[int], values: list[float]) -> list[int]:
    """Hold input values at the value references ``vrs``: all of them, or none.

    Parameters
    ----------
    held : list of float
        The values the inputs hold, changed in place.
    index : dict of int to int
        Value reference to position in ``held``.
    vrs : sequence of int
        The value references set.
    values : list of float
        Their values.

    Returns
    -------
    list of int
        The positions set.

    Raises
    ------
    KeyError
        If a value reference is no input (nothing is set).
    ValueError
        If a value is not finite (nothing is set).
    """
    positions = [index[vr] for vr in vrs]
    if not finite_sum(values):
        raise ValueError("an input value is not finite")
    for position, value in zip(positions, values):
        held[position] = float(value)  # a float in the compiled and in the source form alike
    return positions
