"""tests/tools.py: a missing tool skips a test on a developer's machine and fails it with ``CI`` set."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from tools import require_module, require_tool

MISSING = "mwip-no-such-tool"
HERE = Path(__file__).resolve().parent


def outcome(call, *args) -> tuple[type, str]:
    """How ``call(*args)`` ends a test: pytest's skip or fail exception, and its message."""
    with pytest.raises((pytest.skip.Exception, pytest.fail.Exception)) as info:
        call(*args)
    return info.type, str(info.value)


@pytest.mark.parametrize("ci", ["", "true"])
def test_a_missing_tool_skips_without_ci_and_fails_with_it(monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    expected = pytest.fail.Exception if ci else pytest.skip.Exception
    cases = [
        ((MISSING, None, "the reason"), f"needs {MISSING}: the reason"),
        (("unshare -m", False, "not permitted"), "needs unshare -m: not permitted"),
    ]
    for args, message in cases:
        kind, text = outcome(require_tool, *args)
        assert kind is expected and text.startswith(message), (kind, text)
    kind, text = outcome(require_module, "mwip_no_such_module")
    assert kind is expected and text.startswith("needs the Python module mwip_no_such_module"), (kind, text)


def test_a_present_tool_passes_with_ci_set(monkeypatch):
    monkeypatch.setenv("CI", "true")
    assert require_tool("sh") is not None
    assert require_tool("a fact", True) is None
    assert require_module("sys") is sys


def test_needs_tool_is_an_autouse_fixture_of_the_module(tmp_path):
    module = tmp_path / "test_one.py"
    module.write_text(
        f"from tools import needs_tool\n\n_tool = needs_tool({MISSING!r}, why='each test')\n\n"
        "def test_one():\n    pass\n\ndef test_two():\n    pass\n"
    )
    for ci, result in (("true", "2 errors"), ("", "2 skipped")):
        env = {**os.environ, "CI": ci, "PYTHONPATH": str(HERE)}
        command = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:randomly", "-rA", str(module)]
        p = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
        assert result in p.stdout and f"needs {MISSING}: each test" in p.stdout, p.stdout
