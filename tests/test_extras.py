"""The core install and its extras: a command that needs an extra says which, in one line."""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import pytest

from mwip_cosim import cli
from mwip_cosim.extras import MissingExtraError, require_extra

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _names(requirements: list[str]) -> set[str]:
    return {r.split(";")[0].split("[")[0].split(">")[0].split("=")[0].split("<")[0].strip() for r in requirements}


def test_core_install_holds_what_the_main_job_and_the_verification_import():
    core = _names(PROJECT["dependencies"])
    assert {"pythonfmu", "fmpy", "numpy", "scipy", "hypothesis", "cvxpy", "matplotlib", "control", "sympy"} <= core
    # The heavy tools of single commands are extras, not the core.
    assert not core & {"dask", "pandas", "pyarrow", "libcosimpy", "fmu-manipulation-toolbox", "ziglang", "mkdocs"}


def test_test_extra_holds_every_other_extra_but_docs():
    extras = PROJECT["optional-dependencies"]
    test = " ".join(extras["test"])
    for extra in ("sweep", "interop", "cross"):
        assert extra in test.split("[", 1)[1].split("]", 1)[0].split(","), extra


def test_require_extra_names_the_extra_and_the_pip_command():
    require_extra(("json",), "sweep", "x")  # present: no error
    with pytest.raises(MissingExtraError, match=r"^x needs the \[sweep\] extra \(no_such_mod not installed\): "):
        require_extra(("json", "no_such_mod"), "sweep", "x")


def test_sweep_without_its_extra_is_one_line_and_exit_1(monkeypatch, capsys, tmp_path):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "distributed" else real(name, *a))
    code = cli.main(["sweep", "--samples", "1", "--fmus", str(tmp_path), "--out", str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err == [
        "mwip-cosim: error: mwip-cosim sweep needs the [sweep] extra (distributed not installed): "
        "pip install 'mwip-cosim[sweep]'"
    ]


def test_the_core_commands_import_without_any_extra():
    """A fresh interpreter in which the extras' modules cannot be imported still runs the core path."""
    import subprocess
    import sys

    blocked = ["dask", "distributed", "pandas", "pyarrow", "libcosimpy", "fmu_manipulation_toolbox", "ziglang"]
    script = (
        "import sys\n"
        f"for name in {blocked!r}: sys.modules[name] = None  # import raises ImportError\n"
        "import mwip_cosim.cli, mwip_cosim.reporting.paper, mwip_cosim.master, verification.runner\n"
        "sys.exit(mwip_cosim.cli.main(['lqr']))\n"
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "K1=" in run.stdout
