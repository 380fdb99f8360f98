"""The README's variable tables are the FMUs' own, and its two commands are what CI runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from mwip_cosim.build import variables_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


@pytest.mark.integration
@pytest.mark.parametrize("model", ["MwipPlant", "TsmcNdoController", "TsmcController", "LqrController"])
def test_variable_table_matches_the_fmu(fmus, model):
    assert variables_markdown(fmus / f"{model}.fmu") in README, (
        f"README's table of {model}.fmu is stale; regenerate it with mwip_cosim.build.variables_markdown"
    )


def test_readme_opens_with_the_two_commands_and_ci_runs_the_second():
    blocks = [b.split("```", 1)[0].strip() for b in README.split("```sh\n")[1:3]]
    assert blocks == ["pip install . && mwip-cosim paper", 'pip install -e ".[test]" && pytest']
    assert 'pip install -e ".[test]" && pytest' in (ROOT / ".ci" / "run").read_text()
