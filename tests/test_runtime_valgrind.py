"""The FMU runtime under valgrind's memcheck, in the plain C host: no invalid read, write or free.

Three paths through the runtime: a short closed loop (plant and controller), an error path
(an invalid parameter: fmi2ExitInitializationMode and fmi2DoStep return fmi2Error), and an
exception path (do_step raises ZeroDivisionError: fmi2Error with the traceback logged, then
fmi2Reset, a step, fmi2FreeInstance). Each runs with the interpreter the FMU recorded and, when
one is installed, with a CPython >= 3.12 through ``MWIP_LIBPYTHON`` (no suppression needed
there, see :data:`GH_102509`). Leaks are not the subject (an embedded interpreter that is never
finalized keeps everything): ``--errors-for-leak-kinds=none --leak-check=no``.

A test plants a double ``Py_DecRef`` in a copy of the runtime and checks that this harness
reports it: the checks above can fail. Then one fmpy process life of ``exit_campaign.py`` runs
under memcheck (the exit path of a Python host, where pythonfmu 0.7's runtime wrote into freed
memory), and the same life with pythonfmu 0.7's own binary must show that bug.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from tools import needs_tool, require_tool

from mwip_cosim.build import c_host_env
from mwip_cosim.build import unpack_fmu as unpack

VALGRIND = shutil.which("valgrind")
pytestmark = pytest.mark.integration
_valgrind = needs_tool("valgrind", why="memcheck runs the runtime (Debian's valgrind, .ci/run)")

PYENV_VERSIONS = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"

#: What memcheck must never report (the ERROR SUMMARY counts the rest).
INVALID = ("Invalid read", "Invalid write", "Invalid free", "free'd", "Mismatched free", "Syscall param")

#: Valgrind suppressions for CPython 3.11 only (documented false positives, never for the runtime).
#:
#: python/cpython#102509 (and #119022 for 3.11): ``_PyLong_New`` leaves ``ob_digit[0]`` of a
#: zero-sized int uninitialised, and ``maybe_small_long``/``medium_value`` read it (then multiply
#: it by the size, 0). Memcheck therefore taints the small-int pointer computed from it, and
#: every later use of that pointer (Py_INCREF, Py_TYPE in ceval, ...) is an undefined-value
#: error inside libpython: ~900 errors from 20 contexts at interpreter start-up, every one with
#: ``--track-origins=yes`` created by ``_PyLong_New`` (checked for all three cases). Fixed in
#: 3.12 (python/cpython#102510), not backported to 3.11 (security fixes only). Suppressed: only
#: undefined-value errors (Cond, Value8) whose innermost frame is in libpython3.11; an invalid
#: read, write or free is never suppressed, nor an error whose innermost frame is the runtime's.
GH_102509 = """\
{
   cpython-gh-102509-cond
   Memcheck:Cond
   obj:*/libpython3.11.so*
}
{
   cpython-gh-102509-value8
   Memcheck:Value8
   obj:*/libpython3.11.so*
}
"""


def recorded_minor(fmu_dir: Path) -> tuple[int, int] | None:
    text = (fmu_dir / "resources" / "runtime.txt").read_text()
    m = re.search(r"^libpython=.*libpython(\d+)\.(\d+)", text, re.M)
    return (int(m.group(1)), int(m.group(2))) if m else None


def clean_libpython() -> Path | None:
    """The newest installed pyenv CPython >= 3.12 (python/cpython#102509 fixed), if any."""
    found = []
    for prefix in PYENV_VERSIONS.glob("3.*.*"):
        m = re.fullmatch(r"3\.(\d+)\.(\d+)", prefix.name)
        library = prefix / "lib" / f"libpython3.{m.group(1)}.so.1.0" if m else None
        if m and int(m.group(1)) >= 12 and library.is_file():
            found.append(((int(m.group(1)), int(m.group(2))), library))
    return max(found)[1] if found else None


def valgrind(tmp: Path, minor: tuple[int, int] | None, *options: str) -> list[str]:
    """The memcheck command line, with the suppressions that the interpreter of version ``minor`` needs."""
    command = [VALGRIND, "--errors-for-leak-kinds=none", "--leak-check=no", "--num-callers=30", *options]
    if minor == (3, 11):
        supp = tmp / "cpython-gh-102509.supp"
        supp.write_text(GH_102509)
        command.append(f"--suppressions={supp}")
    return command


def memcheck(c_host: Path, args: list[str], tmp: Path, libpython: Path | None, minor) -> subprocess.CompletedProcess:
    """The C host under memcheck; ``libpython`` through MWIP_LIBPYTHON (None: the recorded one) of version ``minor``."""
    env = c_host_env()
    # CPython documents PYTHONMALLOC=malloc for valgrind: pymalloc's address_in_range() reads
    # arena headers it may not own, uninitialised by design, which memcheck reports; with the C
    # allocator every object is its own malloc block, so a use after free is an invalid read.
    env["PYTHONMALLOC"] = "malloc"
    if libpython is not None:
        env["MWIP_LIBPYTHON"] = str(libpython)
    command = [*valgrind(tmp, minor, "--error-exitcode=99"), str(c_host), *args]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)


def reports(stderr: str) -> list[str]:
    """memcheck's error reports in ``stderr``."""
    kinds = re.compile(r"==\d+== (Invalid|Conditional|Use of|Syscall|Mismatched|Source and destination)")
    return [block for block in re.split(r"==\d+== \n", stderr) if kinds.search(block)]


def error_blocks(stderr: str, limit: int = 3) -> str:
    """The first memcheck error reports of ``stderr`` (for a failure message)."""
    return "\n".join(reports(stderr)[:limit]) or stderr[-3000:]


def assert_clean(p: subprocess.CompletedProcess) -> None:
    summary = re.search(r"ERROR SUMMARY: .*", p.stderr)
    assert summary, p.stderr[-3000:]
    assert summary.group(0).startswith("ERROR SUMMARY: 0 errors"), f"{summary.group(0)}\n{error_blocks(p.stderr)}"
    found = [text for text in INVALID if text in p.stderr]
    assert not found, f"{found}\n{error_blocks(p.stderr)}"
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout[-2000:]}\n{error_blocks(p.stderr)}"


@pytest.fixture(params=["recorded", "python>=3.12"])
def interpreter(request, unpacked):
    """(MWIP_LIBPYTHON or None, its minor version) for the memcheck runs."""
    if request.param == "recorded":
        minor = recorded_minor(unpacked["MwipPlant"])
        require_tool("a shared libpython recorded by the FMUs", minor is not None, "the C host loads it")
        return None, minor
    library = clean_libpython()
    what = f"a CPython >= 3.12 with a shared libpython under {PYENV_VERSIONS}"
    require_tool(what, library is not None, "memcheck with no suppression")
    return library, tuple(int(x) for x in re.search(r"libpython(\d+)\.(\d+)", library.name).groups())


def test_closed_loop(c_host, unpacked, interpreter, tmp_path):
    args = ["loop", str(unpacked["MwipPlant"]), str(unpacked["TsmcNdoController"]), "0.01", "0.001"]
    p = memcheck(c_host, args, tmp_path, *interpreter)
    assert_clean(p)
    assert "failed=0" in p.stdout, p.stdout


def test_error_path_invalid_parameter(c_host, unpacked, interpreter, tmp_path):
    p = memcheck(c_host, ["init", str(unpacked["MwipPlant"]), "0", "mw=-1"], tmp_path, *interpreter)
    assert_clean(p)
    assert "fmi2ExitInitializationMode returned 3" in p.stdout, p.stdout
    assert "[instance 3 logStatusError] parameter mw = -1.0 is out of range" in p.stdout, p.stdout
    assert "fmi2DoStep returned 3" in p.stdout and p.stdout.rstrip().endswith("freed"), p.stdout


@pytest.fixture(scope="module")
def raising_dir(raising_fmu, tmp_path_factory) -> Path:
    return unpack(raising_fmu, tmp_path_factory.mktemp("raising_unpacked"))


def assert_exception_path(stdout: str) -> None:
    statuses = re.findall(r"^fmi2DoStep returned (\d+)$", stdout, re.M)
    assert statuses == ["0", "0", "3", "3"], stdout  # t = 0, 1 ms; then do_step raises at t = 2 ms
    assert stdout.count("[instance 3 logStatusError] do_step raised a Python exception:") == 1, stdout
    assert stdout.count("Traceback (most recent call last):") == 1, stdout
    assert stdout.count("ZeroDivisionError: division by zero") == 1, stdout
    # The instance is then in the error state (FMI 2.0, 4.2.4): the next step is refused before the slave.
    assert "fmi2DoStep: not allowed in state error" in stdout, stdout
    tail = stdout[stdout.rindex("not allowed in state error") :]
    assert "fmi2Reset returned 0" in tail and "fmi2DoStep after reset returned 0" in tail, stdout
    assert stdout.rstrip().endswith("freed"), stdout


def test_exception_path_then_reset_and_free(c_host, raising_dir, interpreter, tmp_path):
    p = memcheck(c_host, ["step", str(raising_dir), "4"], tmp_path, *interpreter)
    assert_clean(p)
    assert_exception_path(p.stdout)


def test_a_planted_double_decref_is_reported(c_host, raising_dir, tmp_path):
    """A copy of the runtime whose fmi2FreeInstance releases a bound method twice must fail the checks."""
    from mwip_cosim.build import RUNTIME_DIR, c_compiler, fmi_headers

    src = tmp_path / "runtime"
    shutil.copytree(RUNTIME_DIR, src)
    code = (src / "fmi2_python.c").read_text()
    start = code.find("void fmi2FreeInstance(")
    anchor = code.find("release_slave(in);", start)
    if start < 0 or anchor < 0:
        pytest.fail("fmi2FreeInstance no longer calls release_slave(in): update the planted defect")
    planted = "py.Py_DecRef(in->methods[M_DO_STEP]); /* planted: released again by release_slave */ "
    (src / "fmi2_python.c").write_text(code[:anchor] + planted + code[anchor:])
    library = tmp_path / "planted.so"
    command = [*c_compiler(), "-shared", "-fPIC", "-O2", "-g", "-std=c99", "-D_GNU_SOURCE", "-fvisibility=hidden"]
    command += [f"-I{fmi_headers()}", "-o", str(library), *map(str, sorted(src.glob("*.c"))), "-ldl", "-lpthread"]
    subprocess.run(command, check=True, capture_output=True, text=True)
    fmu = tmp_path / "RaisingSlave"
    shutil.copytree(raising_dir, fmu)
    shutil.copy(library, fmu / "binaries" / "linux64" / "RaisingSlave.so")

    p = memcheck(c_host, ["step", str(fmu), "4"], tmp_path, None, recorded_minor(fmu))
    assert_exception_path(p.stdout)  # without valgrind the defect goes unnoticed: the host runs to its end
    with pytest.raises(AssertionError, match="Invalid read"):
        assert_clean(p)
    assert p.returncode == 99
    report = error_blocks(p.stderr, limit=1)
    assert "Py_DecRef" in report and "release_slave (fmi2_python.c:" in report and "fmi2FreeInstance" in report
    assert "free'd" in report, report


#: Frames that make a memcheck report ours: the FMU binaries (the runtime), and process exit.
OURS = ("/binaries/linux64/", "_dl_fini", "__run_exit_handlers", "Py_FinalizeEx", "_PyRuntime_Finalize")


def test_fmpy_process_life(unpacked, tmp_path):
    """One fmpy life of exit_campaign.py under memcheck: load both FMUs, step, free, unload, Py_Finalize, exit.

    pythonfmu 0.7's binary fails here at every exit (an invalid read in its finalizePythonInterpreter,
    from _dl_fini, of a block that a static destructor freed). The process also loads fmpy's own
    dependencies, not ours to check (valgrind 3.19 reports glibc's SSE2 strncmp in ld.so's is_dst
    reading past rpath strings, and lxml's module init): only reports with a frame in the FMU's
    binary or in the exit path fail this test; the rest is printed.
    """
    import exit_campaign

    minor = sys.version_info[:2]
    plant, controller = str(unpacked["MwipPlant"]), str(unpacked["TsmcNdoController"])
    life = [sys.executable, "-c", exit_campaign.FMPY_LIFE, plant, controller, str(exit_campaign.STEPS), "0.001"]
    env = {**os.environ, "PYTHONMALLOC": "malloc"}  # see memcheck()
    # No --error-exitcode: the exit code is the life's own.
    p = subprocess.run([*valgrind(tmp_path, minor), *life], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout}\n{error_blocks(p.stderr)}"
    assert "theta_b_end=" in p.stdout, p.stdout
    ours = [report for report in reports(p.stderr) if any(frame in report for frame in OURS)]
    foreign = [report for report in reports(p.stderr) if report not in ours]
    print(f"{len(foreign)} memcheck reports without a frame of ours:", *foreign, sep="\n")
    assert not ours, "\n".join(ours)


def test_pythonfmu_0_7_fails_the_fmpy_process_life(unpacked, tmp_path):
    """The check above on pythonfmu 0.7's own binary (shipped with pythonfmu) must report its exit bug."""
    import exit_campaign
    import pythonfmu

    stock = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    require_tool(f"pythonfmu's binary at {stock}", stock.is_file(), "the check must find pythonfmu 0.7's exit bug")
    dirs = []
    for model in ("MwipPlant", "TsmcNdoController"):
        target = tmp_path / model
        shutil.copytree(unpacked[model], target)
        if not (target / "resources" / "slavemodule.txt").is_file():
            pytest.skip("the FMUs no longer carry resources/slavemodule.txt, which pythonfmu's binary reads")
        shutil.copy(stock, target / "binaries" / "linux64" / f"{model}.so")
        dirs.append(str(target))
    life = [sys.executable, "-c", exit_campaign.FMPY_LIFE, *dirs, str(exit_campaign.STEPS), "0.001"]
    env = {**os.environ, "PYTHONMALLOC": "malloc"}
    command = [*valgrind(tmp_path, sys.version_info[:2]), *life]
    p = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    # fmpy's freeInstance does not unload it (the life says so and exits 1, through a normal exit) ...
    assert "still mapped after freeInstance" in p.stderr, p.stderr[-3000:]
    # ... and at exit its library destructor reads what a static destructor freed.
    ours = [report for report in reports(p.stderr) if any(frame in report for frame in OURS)]
    assert any("finalizePythonInterpreter" in report and "free'd" in report for report in ours), error_blocks(p.stderr)
