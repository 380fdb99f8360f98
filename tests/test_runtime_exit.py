"""Process exit with the FMUs loaded and unloaded: 100 lives, two at a time (``exit_campaign.py``).

pythonfmu 0.7's runtime corrupted the heap at process exit now and then (exit 134,
"corrupted double-linked list"). Every life here is a separate process, half fmpy, half the
plain C host; each must exit 0 with no crash text on stderr. The soak run of 1000 lives is
in ``exit_campaign.py``'s docstring.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import exit_campaign
import pytest

pytestmark = pytest.mark.integration
HERE = Path(__file__).resolve().parent

CI_LIVES = 100


def test_100_lives_two_at_a_time_all_exit_0(fmus, c_host):
    campaign = exit_campaign.run_campaign(fmus, CI_LIVES, jobs=2, c_host=c_host)
    print(campaign.summary())
    assert len(campaign.lives) == CI_LIVES
    assert {life.kind for life in campaign.lives} == {"fmpy", "c_host"}
    assert [life.returncode for life in campaign.lives] == [0] * CI_LIVES, campaign.summary()
    assert not [life for life in campaign.lives if life.crash_texts], campaign.summary()
    assert not campaign.failed, campaign.summary()
    # Every life ran the same 50 steps of the closed loop: one value, bit for bit, in both hosts.
    assert len(campaign.values) == 1, campaign.summary()


def test_the_command_line_runs_a_short_campaign(fmus, c_host, tmp_path):
    report = tmp_path / "lives.json"
    command = [sys.executable, str(HERE / "exit_campaign.py"), "--fmus", str(fmus), "--lives", "2", "--jobs", "2"]
    p = subprocess.run(
        [*command, "--c-host", str(c_host), "--json", str(report)], capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stdout + p.stderr
    assert "2 lives (1 c_host, 1 fmpy)" in p.stdout and p.stdout.rstrip().endswith("PASS")
    assert '"returncode": 0' in report.read_text()


@pytest.mark.parametrize(
    ("code", "expected"),
    [
        ("import os; os.abort()", "killed by SIGABRT"),
        ("import sys; sys.stderr.write('corrupted double-linked list\\n')", "stderr: ['corrupted']"),
        ("import sys; sys.stderr.write('free(): invalid pointer\\n'); sys.exit(134)", "exit 134"),
        ("print('no value')", "no theta_b_end printed"),
    ],
    ids=["abort", "heap-message", "exit-134", "no-value"],
)
def test_a_crashed_life_is_recorded_as_failed(code, expected):
    # The campaign's own judgement, on processes that fail as pythonfmu 0.7's did (or print nothing).
    life = exit_campaign.run_life(0, [sys.executable, "-c", code], {}, "fmpy", timeout=60)
    assert not life.ok
    assert expected in life.describe()


def test_a_life_that_hangs_is_recorded_as_failed():
    life = exit_campaign.run_life(0, [sys.executable, "-c", "import time; time.sleep(30)"], {}, "fmpy", timeout=0.5)
    assert life.returncode is None and not life.ok
    assert "timed out" in life.describe()
