"""Atomic file writes: a reader never sees a truncated file."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO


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
