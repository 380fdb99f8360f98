"""The optional parts of the install: which extra a command needs, said in one line when it is missing.

The core install (``pip install mwip-cosim``) runs the FMUs, the master, ``mwip-cosim paper``,
``lqr`` and ``verify``. The rest is in extras of ``pyproject.toml``: ``[sweep]`` (dask, pandas,
pyarrow), ``[interop]`` (libcosim, fmu-manipulation-toolbox), ``[cross]`` (zig), ``[docs]``,
``[test]`` (what the whole test suite needs) and ``[all]``.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence

from mwip_cosim.master import CosimError

#: What each extra brings that a command imports (top-level module names).
SWEEP = ("pandas", "pyarrow", "distributed")
LIBCOSIM = ("libcosimpy",)
#: Modules of the [interop] extra that ``mwip-cosim export-fmu`` needs.
CONTAINER = ("fmu_manipulation_toolbox",)


class MissingExtraError(CosimError):
    """A command needs an extra of the install that is not there."""


def require_extra(modules: Sequence[str], extra: str, what: str) -> None:
    """Raise :class:`MissingExtraError` unless every module in ``modules`` can be imported.

    Parameters
    ----------
    modules : sequence of str
        Top-level modules the command imports (``"distributed"``, ``"pandas"``).
    extra : str
        The extra of ``pyproject.toml`` that installs them.
    what : str
        What needs them, for the message (``"mwip-cosim sweep"``).

    Raises
    ------
    MissingExtraError
        With one line: what is missing and the ``pip install`` that adds it.
    """
    missing = [name for name in modules if importlib.util.find_spec(name) is None]
    if missing:
        raise MissingExtraError(
            f"{what} needs the [{extra}] extra ({', '.join(missing)} not installed): pip install 'mwip-cosim[{extra}]'"
        )
