"""The installed command line, run in subprocesses as a user would."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tools import require_module

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[1]


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mwip_cosim.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_simulate_writes_every_output(fmus, tmp_path):
    out = tmp_path / "r.csv"
    p = run("simulate", "--fmus", str(fmus), "--stop-time", "0.5", "--output", str(out), "--set", "controller.phi=0.1")
    assert p.returncode == 0, p.stderr
    header = out.read_text().splitlines()[0].split(",")
    assert header == [
        "time",
        *(f"plant.{n}" for n in ("theta_w", "omega_w", "theta_b", "omega_b", "fallen")),
        *(f"controller.{n}" for n in ("u", "S", "tau_d1_hat", "tau_d2_hat", "v")),
    ]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (501, 11)
    assert "wrote" in p.stdout and "did not fall" in p.stdout


@pytest.mark.parametrize(
    ("args", "code", "text"),
    [
        (("simulate", "--set", "plant.mb=-3"), 1, "plant: parameter mb = -3.0 is out of range: allowed (0, inf)"),
        (
            ("simulate", "--set", "controller.phi=0"),
            1,
            "controller: parameter phi = 0.0 is out of range: allowed (0, inf)",
        ),
        (("simulate", "--set", "plant.mb"), 2, "expected instance.variable=value"),
        (("simulate", "--set", "ctrl.phi=1"), 1, "no instance 'ctrl'"),
        (("simulate", "--step", "-1"), 1, "step size must be a positive"),
        (("simulate", "--controller", "pid"), 2, "invalid choice"),
        (("verify", "--X", "1,2"), 2, "expected four numbers c1,c2,c3,c4"),
        (("verify", "--box", "mb=5:1"), 2, "need low <= high"),
        (("verify", "--box", "mb=-1:2"), 2, "need 0 < low <= high"),
        (("verify", "--profile", "huge"), 2, "invalid choice"),
    ],
)
def test_errors_are_one_line_and_nonzero(request, tmp_path, args, code, text):
    """Bad arguments of ``simulate`` and ``verify``: exit code 2 (usage) or 1 (a one-line error)."""
    command, *rest = args
    if command == "simulate":
        fmus = request.getfixturevalue("fmus")  # verify rejects its arguments before it needs FMUs
        rest = ["--fmus", str(fmus), "--stop-time", "0.1", "--output", str(tmp_path / "x.csv"), *rest]
    else:
        rest = ["--out", str(tmp_path), *rest]
    p = run(command, "-q", *rest)
    assert p.returncode == code
    assert text in p.stderr
    if code == 1:
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_missing_fmus_directory(tmp_path):
    p = run("simulate", "--fmus", str(tmp_path / "none"), "-q")
    assert p.returncode == 1
    assert "not found (build it with `python build_fmus.py`)" in p.stderr


def test_build_fmus_script_from_the_tree(tmp_path):
    """`python build_fmus.py --out DIR` builds and validates every FMU."""
    p = subprocess.run(
        [sys.executable, str(ROOT / "build_fmus.py"), "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in tmp_path.glob("*.fmu")) == [
        "LqrController.fmu",
        "MwipPlant.fmu",
        "TsmcController.fmu",
        "TsmcNdoController.fmu",
    ]
    assert p.stdout.count("fmpy validate: no problems") == 4


def test_validate_command(fmus):
    p = run("validate", "--fmus", str(fmus))
    assert p.returncode == 0
    assert "MwipPlant.fmu: no problems" in p.stdout


@pytest.mark.parametrize("model", ["MwipPlant", "TsmcNdoController", "TsmcController", "LqrController"])
def test_fmpy_simulate_each_fmu_alone(fmus, tmp_path, model):
    """`fmpy simulate X.fmu --output-file r.csv` with the defaults gives a meaningful result."""
    out = tmp_path / f"{model}.csv"
    p = subprocess.run(
        [sys.executable, "-m", "fmpy.cli", "simulate", str(fmus / f"{model}.fmu"), "--output-file", str(out)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    lines = out.read_text().splitlines()
    names = [n.strip('"') for n in lines[0].split(",")]
    last = dict(zip(names, lines[-1].split(",")))
    assert float(last["time"]) == 30.0
    if model == "MwipPlant":
        assert float(last["fallen"]) == 1.0 and abs(float(last["theta_b"])) == pytest.approx(np.pi / 2)
    else:
        first = dict(zip(names, lines[1].split(",")))
        u0 = {"TsmcNdoController": -83.268, "LqrController": -167.9356}.get(model)
        if u0 is not None:
            assert float(first["u"]) == pytest.approx(u0, abs=1e-3)
        assert all(np.isfinite(float(x)) for x in lines[-1].split(",")[1:])


def test_lqr_command_prints_gains_that_the_fmu_accepts(fmus, tmp_path):
    p = run("lqr", "--Q", "1,1000,10", "--R", "1")
    assert p.returncode == 0, p.stderr
    sets = p.stdout.strip().splitlines()[-1].split()
    out = tmp_path / "lqr.csv"
    q = run(
        "simulate", "--fmus", str(fmus), "--controller", "lqr", "--stop-time", "5", "-q", "--output", str(out), *sets
    )
    assert q.returncode == 0, q.stderr
    assert "did not fall" in q.stdout


def test_build_without_pythonfmu_says_so_in_one_line(tmp_path):
    code = (
        "import sys; sys.modules['pythonfmu'] = None; from mwip_cosim.build import main; "
        f"sys.exit(main(['--out', {str(tmp_path)!r}]))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 1
    assert p.stderr.strip().splitlines() == [
        f"error: pythonfmu is not installed in {sys.executable}; install the project first: pip install -e ."
    ]


def test_build_without_a_c_compiler_stops_with_one_line(tmp_path):
    """No $CC and no cc/gcc/clang on PATH: no FMU at all (never one without its binary), one line."""
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "CC"} | {"PATH": str(empty)}
    p = subprocess.run(
        [sys.executable, str(ROOT / "build_fmus.py"), "--out", str(tmp_path / "fmus")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert p.returncode == 1
    assert p.stderr.strip().splitlines() == [
        "error: building the FMUs needs a C compiler for their binary (none of $CC, cc, gcc, clang found); "
        "install one, e.g. apt-get install gcc, or set CC"
    ]
    assert not list((tmp_path / "fmus").glob("*.fmu"))


def test_export_fmu_writes_the_closed_loop_as_one_fmu(fmus, tmp_path):
    require_module("fmu_manipulation_toolbox", why="the [interop] extra")
    from fmpy import read_model_description

    out = tmp_path / "MwipClosedLoop.fmu"
    p = run("export-fmu", "--fmus", str(fmus), "--out", str(out), "--fmi", "3", "--set", "plant.mb=300")
    assert p.returncode == 0, p.stderr
    assert "wrote" in p.stdout and "FMI 3.0" in p.stdout
    md = read_model_description(str(out))
    assert md.fmiVersion == "3.0" and "plant.theta_b" in {v.name for v in md.modelVariables}


@pytest.mark.parametrize(
    ("args", "code", "text"),
    [
        (("--set", "plant.mb=-3"), 1, "plant: parameter mb = -3.0 is out of range"),
        (("--set", "plant.nope=1"), 1, "has no variable 'nope'"),
        (("--out", "my-loop.fmu"), 1, "must be IDENTIFIER.fmu"),
        (("--fmi", "1"), 2, "invalid choice"),
        (("--step", "0"), 1, "need a positive finite step"),
    ],
)
def test_export_fmu_errors_are_one_line(fmus, tmp_path, args, code, text):
    require_module("fmu_manipulation_toolbox", why="the [interop] extra")
    p = run("export-fmu", "--fmus", str(fmus), "--out", str(tmp_path / "Loop.fmu"), *args, cwd=tmp_path)
    assert p.returncode == code and text in p.stderr, p.stderr
    if code == 1:
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not list(tmp_path.glob("*.fmu"))


@pytest.mark.parametrize(
    ("against", "text"),
    [
        (("no-such-mwip-cosim", "."), "--against no-such-mwip-cosim: no such executable"),
        ((sys.executable, "."), "no MwipPlant.fmu there"),
    ],
)
def test_bench_against_a_build_that_is_not_there_is_one_line(fmus, tmp_path, against, text):
    """`bench --against CLI FMUS` checks both before any measurement."""
    p = run("bench", "--fmus", str(fmus), "--out", str(tmp_path), "-q", "--against", *against, cwd=tmp_path)
    assert p.returncode == 1
    assert text in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
