"""The shared progress display and atomic writers of mwip_cosim.reporting (no FMU needed)."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import pytest

from mwip_cosim.files import atomic_write_json, atomic_write_text
from mwip_cosim.reporting.progress import progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_whole_lines_and_no_flood():
    """Not a terminal: 10 000 updates within the log interval print the first and the last state only."""
    log = io.StringIO()
    with progress("job", fraction=True, stream=log) as bar:
        for k in range(1, 10_001):
            bar.fraction(k / 10_000)
    text = log.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert 2 <= len(lines) <= 3, lines
    assert lines[0].startswith("job:   0%") and lines[-1].startswith("job: 100%")


def test_a_terminal_is_redrawn_in_place():
    tty = _Terminal()
    with progress("job", total=3, stream=tty) as bar:
        for k in range(3):
            bar(f"run {k}")
    assert "\r" in tty.getvalue() and "3/3" in tty.getvalue() and "run 2" in tty.getvalue()


def test_quiet_prints_nothing_and_counts_stretch_the_total():
    log = io.StringIO()
    with progress("job", total=2, enabled=False, stream=log) as bar:
        bar("a")
        bar.count(1, 4)
        bar.fraction(1.0)
    assert log.getvalue() == ""
    log = io.StringIO()
    with progress("studies", total=1, stream=log) as bar:
        bar("one")
        bar("two")  # more runs than expected: the bar grows instead of passing 100 %
    assert "2/2" in log.getvalue().splitlines()[-1]


def test_atomic_text_and_json(tmp_path):
    assert atomic_write_text(tmp_path / "a" / "x.md", "# x").read_text() == "# x"
    path = atomic_write_json(tmp_path / "x.json", {"a": [1, 2]}, newline=True)
    assert path.read_text() == json.dumps({"a": [1, 2]}, indent=2) + "\n"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.integration
def test_the_command_line_logs_progress_in_whole_lines(fmus, tmp_path):
    """stderr is a pipe here, as in CI: one line at the start, one at the end, no carriage returns."""
    cmd = [sys.executable, "-m", "mwip_cosim.cli", "simulate", "--fmus", str(fmus), "--stop-time", "0.5"]
    p = subprocess.run([*cmd, "--output", str(tmp_path / "r.csv")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "\r" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert lines[0].startswith("simulate tsmc-ndo, h = 0.001 s:   0%") and " 100%|" in lines[-1], lines
    q = subprocess.run([*cmd, "-q", "--output", str(tmp_path / "q.csv")], capture_output=True, text=True, timeout=300)
    assert q.returncode == 0 and q.stderr == ""
