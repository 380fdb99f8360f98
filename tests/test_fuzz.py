"""Stateful fuzzing of every FMU through random FMI call sequences (``fuzz_fmi.py``), in subprocesses.

The sequences call in and out of the order FMI 2.0's state machine allows; the fuzzer checks each
call against its model of the state machine (the standard's table of ``test_state_machine.py``).

A subprocess per FMU: a crash of the FMU fails this test and does not kill
the suite. The hypothesis profile sets the effort: 1000 sequences per FMU
with ``HYPOTHESIS_PROFILE=thorough``, 200 otherwise (``ci``, ``dev``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
HERE = Path(__file__).resolve().parent
SEQUENCES = 1000 if os.environ.get("HYPOTHESIS_PROFILE") == "thorough" else 200


@pytest.mark.parametrize("model", ["MwipPlant", "TsmcNdoController", "TsmcController", "LqrController"])
def test_random_fmi_call_sequences_keep_every_invariant(fmus, model, tmp_path):
    p = subprocess.run(
        [sys.executable, str(HERE / "fuzz_fmi.py"), str(fmus / f"{model}.fmu"), str(SEQUENCES)],
        capture_output=True,
        text=True,
        timeout=1800,
        cwd=tmp_path,
    )
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-6000:]}"
    assert f"fuzzed {SEQUENCES} sequences" in p.stdout
