"""Tests that need a tool: skipped on a developer's machine without it, failed in CI (``CI`` set).

A skip is not evidence: a CI run that skipped the valgrind, multi-CPython, namespace or sanitizer tests
because their tool was missing would be green without having checked anything. ``.ci/run`` installs
every tool that these tests need (Debian's packages; pyenv's CPythons come with the machine), so in
CI a missing tool is a broken environment and must say so. On a developer's machine the test skips
with the same message, which names the tool and why the test needs it.

Usage::

    from tools import require_tool, require_module, needs_tool

    def test_x():
        valgrind = require_tool("valgrind", why="memcheck runs the runtime")  # its path
        library = installed(...)
        require_tool("CPython 3.12 (pyenv)", library is not None, "its libpython runs the FMU")

    atheris = require_module("atheris", why="the fuzzer")  # like pytest.importorskip

    # every test of a module (an autouse fixture; the attribute name is free):
    _valgrind = needs_tool("valgrind", why="memcheck runs the runtime")

Only tools and packages that CI must have go through here; a skip about an optional fact (a CPU
feature, another platform) stays a plain ``pytest.skip``.
"""

from __future__ import annotations

import importlib
import os
import shutil
from types import ModuleType

import pytest


def in_ci() -> bool:
    """True where a missing tool fails the test (the ``CI`` variable set and not empty, as ``.ci/run`` sets it)."""
    return bool(os.environ.get("CI"))


def missing(what: str, why: str) -> None:
    """Fail (CI) or skip (elsewhere) the running test: ``what`` is not available, and ``why`` it is needed."""
    message = f"needs {what}" + (f": {why}" if why else "")
    if in_ci():
        pytest.fail(f"{message} (CI is set: .ci/run must provide it; a skip would hide the evidence)", pytrace=False)
    pytest.skip(message)


def require_tool(name: str, available: bool | None = None, why: str = "") -> str | None:
    """Require the tool ``name``: skip the test without it, or fail it with ``CI`` set.

    Parameters
    ----------
    name : str
        The command (looked up on ``PATH`` when ``available`` is None) or, with ``available`` given,
        what the test needs in words ("CPython 3.12 (pyenv)", "unshare -m with a tmpfs").
    available : bool or None
        Whether it is there; None: ``shutil.which(name)`` decides.
    why : str
        What the test needs it for (in the skip or failure message).

    Returns
    -------
    str or None
        The command's path when it was looked up on ``PATH``, else None.
    """
    path = shutil.which(name) if available is None else None
    if not (path if available is None else available):
        missing(name, why)
    return path


def require_module(name: str, why: str = "") -> ModuleType:
    """Import and return the module ``name`` (as :func:`pytest.importorskip`), failing in CI when it is missing."""
    try:
        return importlib.import_module(name)
    except ImportError as error:
        missing(f"the Python module {name} ({error})", why)
        raise  # not reached: missing() skips or fails


def needs_tool(name: str, available: bool | None = None, why: str = ""):
    """An autouse fixture that applies :func:`require_tool` to every test of the module it is assigned in.

    The check runs when a test starts (not at import), so a module whose tool is missing is still
    collected, and one ``-k`` outside it is not disturbed.
    """

    @pytest.fixture(autouse=True)
    def fixture():
        require_tool(name, available, why)

    return fixture
