"""FMUs built with one CPython, run by other CPythons: in the C host (``MWIP_LIBPYTHON``) and as Python hosts.

The FMUs are built by the interpreter running the tests; their runtime records its libpython.
A C host loads that one, or the one ``MWIP_LIBPYTHON`` names; a Python host has its own
interpreter. Each installed CPython (pyenv's, ``$PYENV_ROOT/versions/X.Y.Z``; a version not
installed is skipped, or with ``CI`` set fails if it is one of :data:`PROVIDED`) runs the closed
loop; the versions from :data:`OLDEST_WORKING` on must give the build interpreter's result bit for
bit (the model is plain Python floats), the older ones must fail cleanly: no signal,
fmi2Instantiate refused with the reason in the FMI log.

The plant is a copy whose entry script first writes the interpreter's version and standard
library to stderr (:data:`PROBE`), which proves which interpreter ran (``MWIP_LIBPYTHON`` falls
back to the recorded library when it does not load) and where its standard library came from.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest
from tools import require_tool

from mwip_cosim.build import c_host_env

pytestmark = pytest.mark.integration

PYENV_VERSIONS = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
MINORS = [(2, 7), (3, 6), (3, 7), (3, 8), (3, 9), (3, 10), (3, 11), (3, 12), (3, 13), (3, 14)]
#: The CPythons that a machine of the project's kind has under /root/.pyenv/versions (2.7.18, 3.6.15 ...
#: 3.13.0; they come with the machine, Debian has none of them): with CI set, a missing one fails the test.
#: 3.14 is on no such machine yet: without it, its tests skip (in CI too).
PROVIDED = [minor for minor in MINORS if minor <= (3, 13)]
#: The oldest CPython that runs the FMUs: the model's code subscripts builtin types (PEP 585).
OLDEST_WORKING = (3, 9)
#: Why the older ones cannot, as the FMI log says it.
FAILURE_REASON = {
    (2, 7): "lacks functions of the Python stable ABI",  # no PyUnicode_*/PyBytes_* of Python 3
    (3, 6): "SyntaxError: future feature annotations is not defined",  # PEP 563 is 3.7+
    # tuple[float, ...] at import (3.9+). 3.7 would also miss typing.Literal (3.8+) in pythonfmu 0.7, but the
    # FMU's package imports its core before its own copy of pythonfmu, so the core's error comes first.
    (3, 7): "TypeError: 'type' object is not subscriptable",
    (3, 8): "TypeError: 'type' object is not subscriptable",
}
#: The closed loop beyond 5 s, so that late_max_abs_theta_b (max |theta_b| for t >= 5 s) is not 0.
STOP, STEP = "6.0", "0.001"

#: Prepended to the plant's entry script (valid Python 2.7 to 3.14).
PROBE = (
    "import os as _os, sys as _sys\n"
    '_sys.stderr.write("probe: python %s prefix %s stdlib %s\\n" % '
    "(_sys.version.split()[0], _sys.prefix, _os.path.dirname(_os.path.abspath(_os.__file__))))\n"
    "_sys.stderr.flush()\n"  # before 3.9 stderr is block-buffered in a pipe, and the interpreter is never finalized
)

#: A Python host in ~70 lines of ctypes (other interpreters have no fmpy): the closed loop, as the C host runs it.
CTYPES_HOST = textwrap.dedent(
    """
    import ctypes, re, sys
    from ctypes import CFUNCTYPE, POINTER, Structure, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p

    LOGGER = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p)  # variadic in C; no arguments follow


    class Callbacks(Structure):
        _fields_ = [("logger", LOGGER), ("allocate", c_void_p), ("free", c_void_p), ("step_finished", c_void_p),
                    ("environment", c_void_p)]


    def log(env, name, status, category, message):
        sys.stdout.write("[%s %d %s] %s\\n" % (name.decode(), status, (category or b"").decode(), message.decode()))


    libc = ctypes.CDLL(None)
    callbacks = Callbacks(LOGGER(log), ctypes.cast(libc.calloc, c_void_p), ctypes.cast(libc.free, c_void_p), None, None)


    class Fmu(object):
        def __init__(self, directory, name):
            xml = open(directory + "/modelDescription.xml").read()
            identifier = re.search(r'modelIdentifier="([^"]+)"', xml).group(1)
            guid = re.search(r'guid="([^"]+)"', xml).group(1)
            self.vr = dict((n, int(v)) for n, v in re.findall(r'name="([^"]+)" valueReference="(\\d+)"', xml))
            self.lib = ctypes.CDLL("%s/binaries/linux64/%s.so" % (directory, identifier))  # RTLD_LOCAL
            self.lib.fmi2Instantiate.restype = c_void_p
            self.lib.fmi2Instantiate.argtypes = [c_char_p, c_int, c_char_p, c_char_p, POINTER(Callbacks), c_int, c_int]
            uri = ("file://" + directory + "/resources").encode()
            c = self.lib.fmi2Instantiate(name.encode(), 1, guid.encode(), uri, ctypes.byref(callbacks), 0, 0)
            if not c:
                sys.stdout.write("instantiate %s failed\\n" % name)
                sys.exit(2)
            self.c = c_void_p(c)

        def call(self, f, *args):
            status = getattr(self.lib, "fmi2" + f)(self.c, *args)
            if status > 1:
                raise RuntimeError("fmi2%s returned %d" % (f, status))

        def get(self, names):
            vr, out = (c_uint * len(names))(*[self.vr[n] for n in names]), (c_double * len(names))()
            self.call("GetReal", vr, c_size_t(len(names)), out)
            return list(out)

        def set(self, names, values):
            vr = (c_uint * len(names))(*[self.vr[n] for n in names])
            self.call("SetReal", vr, c_size_t(len(names)), (c_double * len(names))(*values))


    plant_dir, controller_dir, stop, h = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
    plant, controller = Fmu(plant_dir, "plant"), Fmu(controller_dir, "controller")
    STATES = ["theta_w", "omega_w", "theta_b", "omega_b"]
    n = int(round(stop / h))
    for fmu in (plant, controller):
        fmu.call("SetupExperiment", c_int(0), c_double(0.0), c_double(0.0), c_int(1), c_double(n * h))
        fmu.call("EnterInitializationMode")
    late = [0.0]


    def exchange(k):
        x = plant.get(STATES)
        controller.set(STATES, x)
        plant.set(["u"], controller.get(["u"]))
        if k * h >= 5.0 and abs(x[2]) > late[0]:
            late[0] = abs(x[2])
        return x


    exchange(0)
    for fmu in (plant, controller):
        fmu.call("ExitInitializationMode")
    exchange(0)
    for k in range(n):
        plant.call("DoStep", c_double(k * h), c_double(h), c_int(1))
        controller.call("DoStep", c_double(k * h), c_double(h), c_int(1))
        x = exchange(k + 1)
    for fmu in (plant, controller):
        fmu.call("Terminate")
        fmu.lib.fmi2FreeInstance(fmu.c)
    sys.stdout.write("loop 0: late_max_abs_theta_b=%.17g theta_b_end=%.17g\\n" % (late[0], x[2]))
    """
)


@dataclass(frozen=True)
class Installed:
    """One installed CPython."""

    version: str
    prefix: Path
    library: Path
    python: Path

    @property
    def minor(self) -> tuple[int, int]:
        return tuple(int(part) for part in self.version.split(".")[:2])


def installed(minor: tuple[int, int]) -> Installed | None:
    """The newest pyenv CPython of ``minor`` with a shared libpython, or None."""
    found = []
    for prefix in PYENV_VERSIONS.glob(f"{minor[0]}.{minor[1]}.*"):
        if not re.fullmatch(r"\d+\.\d+\.\d+", prefix.name):
            continue  # e.g. 3.12.1-debug, 3.13.0t
        # 3.6 and 3.7 carry the ABI flag "m" in the library's name: libpython3.7m.so.1.0.
        libs = [prefix / "lib" / f"libpython{minor[0]}.{minor[1]}{m}.so.1.0" for m in ("", "m")]
        library = next((lib for lib in libs if lib.is_file()), None)
        python = prefix / "bin" / f"python{minor[0]}.{minor[1]}"
        if library and python.is_file():
            patch = tuple(int(p) for p in prefix.name.split("."))
            found.append((patch, Installed(prefix.name, prefix, library, python)))
    return max(found, key=lambda item: item[0])[1] if found else None


def require(minor: tuple[int, int]) -> Installed:
    """The installed CPython ``minor``; without it the test skips, or fails with CI set if a machine has it."""
    inst = installed(minor)
    what = f"CPython {minor[0]}.{minor[1]} with a shared libpython under {PYENV_VERSIONS}"
    if inst is None and minor not in PROVIDED:
        pytest.skip(f"needs {what} (not on this kind of machine)")
    require_tool(what, inst is not None, "pyenv's CPythons come with the machine")
    return inst


def recorded_libpython(fmu_dir: Path) -> str:
    text = (fmu_dir / "resources" / "runtime.txt").read_text()
    return re.search(r"^libpython=(.*)$", text, re.M).group(1).strip()


def loop_values(stdout: str) -> tuple[str, str] | None:
    """(late_max_abs_theta_b, theta_b_end) as printed (%.17g: equal text is equal bits)."""
    m = re.search(r"loop 0: late_max_abs_theta_b=(\S+) theta_b_end=(\S+)", stdout)
    return (m.group(1), m.group(2)) if m else None


def probe(stderr: str) -> dict[str, str] | None:
    m = re.search(r"probe: python (\S+) prefix (\S+) stdlib (\S+)", stderr)
    return dict(zip(("version", "prefix", "stdlib"), m.groups())) if m else None


@pytest.fixture(scope="module")
def probe_plant(unpacked, tmp_path_factory) -> Path:
    """A copy of the unpacked plant whose entry script reports its interpreter (:data:`PROBE`)."""
    target = tmp_path_factory.mktemp("versions") / "MwipPlant"
    shutil.copytree(unpacked["MwipPlant"], target)
    module = re.search(r"^module=(.*)$", (target / "resources" / "runtime.txt").read_text(), re.M).group(1)
    entry = target / "resources" / f"{module}.py"
    entry.write_text(PROBE + entry.read_text())
    return target


def run_c_host(c_host: Path, plant: Path, controller: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(c_host), "loop", str(plant), str(controller), STOP, STEP],
        capture_output=True,
        text=True,
        env={**c_host_env(), **env},
        timeout=300,
    )


@pytest.fixture(scope="module")
def reference(c_host, probe_plant, unpacked) -> tuple[str, str]:
    """The loop's values under the recorded (build) interpreter, with and without the probe."""
    runs = [run_c_host(c_host, plant, unpacked["TsmcNdoController"]) for plant in (probe_plant, unpacked["MwipPlant"])]
    for p in runs:
        assert p.returncode == 0 and "failed=0" in p.stdout, p.stdout + p.stderr
    assert loop_values(runs[0].stdout) == loop_values(runs[1].stdout), "the probe changed the result"
    # The FMUs were built by this interpreter, and the recorded library is its own.
    assert probe(runs[0].stderr)["version"] == ".".join(map(str, sys.version_info[:3]))
    return loop_values(runs[0].stdout)


def check_outcome(p: subprocess.CompletedProcess, inst: Installed, reference: tuple[str, str]) -> None:
    """A working version gives the reference bit for bit; an older one fails cleanly, with its reason logged."""
    out = p.stdout + p.stderr
    assert p.returncode >= 0, f"killed by signal {-p.returncode}:\n{out[-3000:]}"
    info = probe(p.stderr)
    if inst.minor >= OLDEST_WORKING:
        assert p.returncode == 0, out[-3000:]
        assert loop_values(p.stdout) == reference, out[-3000:]
        assert info and info["version"] == inst.version, out[-3000:]  # that interpreter, not a fallback
        # Its own standard library, from its own prefix (PYTHONHOME is not set).
        assert Path(info["stdlib"]) == inst.prefix / "lib" / f"python{inst.minor[0]}.{inst.minor[1]}", info
    else:
        assert p.returncode == 2 and "instantiate plant failed" in p.stdout, out[-3000:]
        assert "[plant 3 logStatusError]" in p.stdout, out[-3000:]  # the reason went through the FMI logger
        assert FAILURE_REASON[inst.minor] in p.stdout, out[-3000:]
        if inst.minor >= (3, 0):
            assert info and info["version"] == inst.version, out[-3000:]


def minor_id(minor: tuple[int, int]) -> str:
    return f"py{minor[0]}.{minor[1]}"


@pytest.mark.parametrize("minor", MINORS, ids=minor_id)
def test_c_host_with_the_libpython_of(minor, c_host, probe_plant, unpacked, reference):
    inst = require(minor)
    p = run_c_host(c_host, probe_plant, unpacked["TsmcNdoController"], MWIP_LIBPYTHON=str(inst.library))
    check_outcome(p, inst, reference)


@pytest.mark.parametrize("minor", MINORS, ids=minor_id)
def test_python_host_of(minor, probe_plant, unpacked, reference):
    # A Python process of another version: the FMU must use that interpreter, the one in the
    # process, and never load the 3.11 recorded in it beside it (two interpreters: a crash).
    inst = require(minor)
    host = [str(inst.python), "-E", "-s", "-c", CTYPES_HOST]  # -E -s: no PYTHON* variables, no user site
    p = subprocess.run(
        [*host, str(probe_plant), str(unpacked["TsmcNdoController"]), STOP, STEP],
        capture_output=True,
        text=True,
        env=c_host_env(),
        timeout=300,
    )
    check_outcome(p, inst, reference)


def test_c_host_with_fmus_that_recorded_different_interpreters(c_host, unpacked, reference, tmp_path):
    # Two FMUs of one co-simulation, built with different CPythons: the first FMU starts its
    # interpreter; the second must use it (it is in the process), not load and start its own.
    build = sys.version_info[:2]
    other = next((inst for m in MINORS if m >= OLDEST_WORKING and m != build and (inst := installed(m))), None)
    require_tool(f"a second CPython >= 3.9 under {PYENV_VERSIONS}", other is not None, "an FMU must record it")
    controller = tmp_path / "TsmcNdoController"
    shutil.copytree(unpacked["TsmcNdoController"], controller)
    runtime = controller / "resources" / "runtime.txt"
    runtime.write_text(re.sub(r"(?m)^libpython=.*$", f"libpython={other.library}", runtime.read_text()))
    p = run_c_host(c_host, unpacked["MwipPlant"], controller)
    assert p.returncode == 0, f"exit {p.returncode}:\n{(p.stdout + p.stderr)[-3000:]}"
    assert loop_values(p.stdout) == reference


def test_the_standard_library_is_the_loaded_librarys_whatever_python3_is_on_path(
    c_host, probe_plant, unpacked, reference, tmp_path
):
    # A `python3` beside a lib/python3.X/os.py, first on PATH: what /usr/bin/python3 of a system
    # CPython of the same minor version is (Debian's /usr/lib/python3.11 has no math module in
    # lib-dynload: "No module named 'math'"); here an empty one (Py_InitializeEx: "Fatal Python
    # error: init_fs_encoding", and the host process exits from inside fmi2Instantiate).
    minor = "{}.{}".format(*sys.version_info[:2])
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "python3").write_text("#!/bin/sh\n")
    (tmp_path / "bin" / "python3").chmod(0o755)
    (tmp_path / "lib" / f"python{minor}").mkdir(parents=True)
    (tmp_path / "lib" / f"python{minor}" / "os.py").write_text("")
    path = f"{tmp_path / 'bin'}{os.pathsep}{c_host_env()['PATH']}"
    p = run_c_host(c_host, probe_plant, unpacked["TsmcNdoController"], PATH=path)
    assert p.returncode == 0, f"exit {p.returncode}:\n{(p.stdout + p.stderr)[-3000:]}"
    assert loop_values(p.stdout) == reference
    library_prefix = Path(recorded_libpython(probe_plant)).parent.parent
    assert Path(probe(p.stderr)["stdlib"]) == library_prefix / "lib" / f"python{minor}"
