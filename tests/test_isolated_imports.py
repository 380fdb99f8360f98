"""Isolated imports: an FMU loaded, stepped and freed in a Python host leaves its ``sys.path`` and modules as they were.

Each host is a fresh process. It imports what the host itself needs, records ``sys.path`` and
``sys.modules`` (the module objects and their files), runs our FMUs, and reports what changed: the
path must be equal, no module removed or replaced, and every new module either one of the FMU's own
(under a top-level name the FMU carries in ``resources/``: its entry script and its package) or of the
standard library. ``pythonfmu`` stays what the host had: the installed one, or none. Before the
isolation, the runtime put ``resources/`` at the front of ``sys.path`` (a deleted folder after fmpy's
run) and the FMU's plain copy of pythonfmu became the host's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

MODELS = ("MwipPlant", "TsmcNdoController", "TsmcController", "LqrController")

#: The host: argv[1] is a JSON object (host, fmus, models, pythonfmu_first). It prints one JSON report.
HOST = r"""
import json, sys
config = json.loads(sys.argv[1])
if config["pythonfmu_first"]:
    import pythonfmu
# What the host itself imports while it runs an FMU, imported before the record: fmpy reads the model
# description with lxml and validates it; our master loads the FMUs with fmpy, checks the parameters
# with the installed mwip and types its result with numpy.
import fmpy, fmpy.fmi2, fmpy.simulation, fmpy.validation, lxml.etree
if config["host"] == "master":
    import mwip.core.validation, mwip_cosim.master, mwip_cosim.scenario, numpy.typing
path = list(sys.path)
modules = dict(sys.modules)
if config["host"] == "fmpy":
    for model in config["models"]:
        fmpy.simulate_fmu(f"{config['fmus']}/{model}.fmu", stop_time=0.01, output_interval=1e-3)
else:
    result = mwip_cosim.scenario.simulate_closed_loop(config["fmus"], "tsmc-ndo", stop_time=0.01, step=1e-3)
    assert result.completed, result.message
def location(module):
    return getattr(module, "__file__", None)
print(json.dumps({
    "path": [path, list(sys.path)],
    "removed": sorted(set(modules) - set(sys.modules)),
    "replaced": sorted(name for name, module in modules.items() if sys.modules.get(name, module) is not module),
    "added": {name: location(sys.modules[name]) for name in sorted(set(sys.modules) - set(modules))},
    "pythonfmu": [location(modules.get("pythonfmu")), location(sys.modules.get("pythonfmu"))],
}))
"""


def own_names(fmu: Path) -> set[str]:
    """The top-level module names an FMU carries: its ``resources/<name>.py`` and ``resources/<name>/``."""
    with zipfile.ZipFile(fmu) as zf:
        names = [n.split("/", 2)[1:] for n in zf.namelist() if n.startswith("resources/")]
    return {parts[0] for parts in names if len(parts) == 2} | {
        parts[0].removesuffix(".py") for parts in names if len(parts) == 1 and parts[0].endswith(".py")
    }


def standard_library(file: str | None) -> bool:
    """True for a module of the standard library: built in or frozen (no file), or under its paths."""
    import sysconfig

    if file is None:
        return True
    paths = sysconfig.get_paths()
    inside = lambda key: Path(file).resolve().is_relative_to(Path(paths[key]).resolve())  # noqa: E731
    return (inside("stdlib") or inside("platstdlib")) and not (inside("purelib") or inside("platlib"))


def run_host(fmus: Path, host: str, models: tuple[str, ...], pythonfmu_first: bool) -> dict:
    config = {"host": host, "fmus": str(fmus), "models": list(models), "pythonfmu_first": pythonfmu_first}
    p = subprocess.run(
        [sys.executable, "-c", HOST, json.dumps(config)], capture_output=True, text=True, timeout=300, cwd=fmus
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return json.loads(p.stdout.splitlines()[-1])


@pytest.mark.parametrize(
    ("host", "models", "pythonfmu_first"),
    [
        ("fmpy", MODELS, False),
        ("fmpy", MODELS, True),
        ("master", ("MwipPlant", "TsmcNdoController"), False),
    ],
    ids=["fmpy-host", "fmpy-host-with-pythonfmu", "our-master"],
)
def test_running_our_fmus_leaves_the_hosts_path_and_modules_as_they_were(fmus, host, models, pythonfmu_first):
    report = run_host(fmus, host, models, pythonfmu_first)
    before, after = report["path"]
    assert after == before
    assert report["removed"] == [] and report["replaced"] == []
    own = set().union(*(own_names(fmus / f"{model}.fmu") for model in models))
    foreign = {
        name: file
        for name, file in report["added"].items()
        if name.partition(".")[0] not in own and not standard_library(file)
    }
    assert foreign == {}
    pythonfmu_before, pythonfmu_after = report["pythonfmu"]
    assert pythonfmu_after == pythonfmu_before
    # Not vacuous: every FMU's modules were loaded here, its own copy of pythonfmu among them.
    for model in models:
        (package,) = {name for name in own_names(fmus / f"{model}.fmu") if name.startswith("mwip_")}
        assert f"{package}.fmi._pythonfmu.fmi2slave" in report["added"], (model, sorted(report["added"]))


@pytest.mark.parametrize("model", MODELS)
def test_an_fmu_carries_pythonfmu_inside_its_own_package_only(fmus, model):
    """No plain ``resources/pythonfmu/``: pythonfmu's modules that the FMU runs, unchanged, in the package."""
    from mwip_cosim.build.fmus import VENDORED_INIT, installed_pythonfmu

    fmu = fmus / f"{model}.fmu"
    (package,) = {name for name in own_names(fmu) if name.startswith("mwip_")}
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        copy = f"resources/{package}/fmi/_pythonfmu/"
        vendored = {n[len(copy) :]: zf.read(n) for n in names if n.startswith(copy)}
        api = zf.read(f"resources/{package}/fmi/pythonfmu_api.py").decode()
    assert not [n for n in names if n.startswith("resources/pythonfmu/")]
    assert own_names(fmu) == {package, f"{model}_{package.rpartition('_')[2]}"}  # the entry script, the package
    assert vendored.pop("__init__.py").decode() == VENDORED_INIT  # pythonfmu's imports its builder
    assert set(vendored) == {
        "_version.py",
        "default_experiment.py",
        "enums.py",
        "fmi2slave.py",
        "logmsg.py",
        "variables.py",
    }
    for name, data in vendored.items():
        assert data == (installed_pythonfmu() / name).read_bytes(), name
    assert "\nfrom ._pythonfmu.fmi2slave import Fmi2Slave\n" in api and "\nfrom pythonfmu" not in api


REBUILD = r"""
import os, sys
import fmpy
from mwip_cosim.build import build_fmus
first, second = sys.argv[1], sys.argv[2]
build_fmus(first, models=["MwipPlant"], quiet=True)
fmpy.simulate_fmu(f"{first}/MwipPlant.fmu", stop_time=0.01)
path, modules = list(sys.path), dict(sys.modules)
build_fmus(second, models=["MwipPlant"], quiet=True)
fmpy.simulate_fmu(f"{second}/MwipPlant.fmu", stop_time=0.01)
assert sys.path == path, (path, sys.path)
replaced = [name for name, module in modules.items() if sys.modules.get(name) is not module]
assert not replaced, replaced
print("rebuilt")
"""


def test_a_build_after_an_fmu_of_the_same_sources_ran_in_the_process(tmp_path):
    """The FMU loaded first keeps its modules; the build imports its own staged copy meanwhile (no guard)."""
    env = {**os.environ, "MWIP_COSIM_ACCELERATE": "0"}  # both builds alike and quick: the same tag
    command = [sys.executable, "-c", REBUILD, str(tmp_path / "first"), str(tmp_path / "second")]
    p = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert p.returncode == 0 and "rebuilt" in p.stdout, p.stdout[-3000:] + p.stderr[-3000:]
