"""Atomic file writes: a reader never sees a truncated file.

The one writer of every result file of the project (CSV, JSON, Markdown, figures, SSP packages, FMUs);
a leaf of the package that imports nothing of the project, so that every layer may use it.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def atomic_write(path: str | Path, write: Callable[[IO], object], binary: bool = False) -> Path:
    """Write through ``write(file)`` into a temp file beside ``path``, then rename it onto ``path``.

    An interrupted write leaves the previous file in place; the result gets
    the usual permissions (``0666 & ~umask``).

    Parameters
    ----------
    path : str or pathlib.Path
        Destination; its directory is created if needed.
    write : callable
        Receives the open file.
    binary : bool, optional
        Open the file in binary mode (for a zip archive, say).

    Returns
    -------
    pathlib.Path
        The written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as f:
            write(f)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`), as it is: no newline is added.

    Parameters
    ----------
    path : str or pathlib.Path
        Destination; its directory is created if needed.
    text : str
        The whole content.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    return atomic_write(path, lambda f: f.write(text))


def atomic_write_json(path: str | Path, data: object, newline: bool = False) -> Path:
    """Write ``data`` as JSON indented by 2 to ``path`` atomically.

    Parameters
    ----------
    path : str or pathlib.Path
        Destination; its directory is created if needed.
    data : object
        Plain data (dicts, lists, numbers, strings).
    newline : bool, optional
        End the file with a newline (the benchmark's and the sweep's files do, the paper's do not).

    Returns
    -------
    pathlib.Path
        The written file.
    """
    return atomic_write_text(path, json.dumps(data, indent=2) + ("\n" if newline else ""))


def atomic_savefig(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG to ``path`` atomically, then close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or pathlib.Path
        Destination; its directory is created if needed.
    dpi : int, optional
        Resolution.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    import matplotlib.pyplot as plt

    try:
        return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi), binary=True)
    finally:
        plt.close(fig)
