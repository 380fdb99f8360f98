"""Scalar measures of a closed-loop trajectory."""

from __future__ import annotations

import numpy as np


def late_max_abs(t: np.ndarray, x: np.ndarray, t_from: float = 5.0) -> float:
    """``max |x(t)|`` over ``t >= t_from``: the late (steady) error.

    Parameters
    ----------
    t : numpy.ndarray
        Times [s].
    x : numpy.ndarray
        Signal at ``t``.
    t_from : float, optional
        Start of the window [s]; 5 s, as in Fig. 6 of the paper.

    Returns
    -------
    float
        The maximum, or NaN if the window is empty.
    """
    window = np.asarray(t) >= t_from
    return float(np.max(np.abs(np.asarray(x)[window]))) if window.any() else float("nan")
