"""The runtime for win64 and darwin64, cross-compiled with zig: built from the one source, checked without running.

linux64 is built and run everywhere else in the suite; here every platform's library is checked for
what can be checked without running it (:func:`mwip_cosim.build.cross.binary_problems`): the FMI 2.0
co-simulation functions exported and nothing else, no Python library linked at load time. Planted
defects (a function not exported, a stub Python library linked in) prove that the check can fail.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from tools import require_tool

from mwip_cosim.build import RUNTIME_SOURCES, BuildError, c_compiler, compile_runtime, cross, fmi_headers

pytestmark = pytest.mark.integration

HAVE_ZIG = importlib.util.find_spec("ziglang") is not None


def require_zig(platform: str = "") -> None:
    """Zig for the win64 and darwin64 builds (the [cross] extra, which the [test] extra installs): fails in CI."""
    if platform != "linux64":
        require_tool("ziglang (pip install .[cross])", HAVE_ZIG, "cross-compiles the runtime for win64 and darwin64")


CROSS = sorted(cross.CROSS_PLATFORMS)
EXTENSION = {"linux64": "so", "win64": "dll", "darwin64": "dylib"}

#: A stub of libpython (one function), and a source that calls it and exports a function of its own.
STUB_PYTHON = """
#ifdef _WIN32
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif
EXPORT int Py_IsInitialized(void) { return 0; }
"""
PLANTED = """
#ifdef _WIN32
#define EXPORT __declspec(dllexport)
#define IMPORT __declspec(dllimport)
#else
#define EXPORT __attribute__((visibility("default")))
#define IMPORT
#endif
IMPORT int Py_IsInitialized(void);
EXPORT int mwip_planted(void) { return Py_IsInitialized(); }
"""


def compile_for(platform: str, out: Path, sources, *, include: Path | None = None, extra=()) -> Path:
    """Compile ``sources`` into ``out/<name>`` with the runtime's flags for ``platform`` (zig or the C compiler)."""
    out.mkdir(parents=True, exist_ok=True)
    target = out / cross.LIBRARY_NAMES[platform]
    includes = ([f"-I{include}"] if include else []) + [f"-I{fmi_headers()}"]
    if platform == "linux64":
        flags = ["-shared", "-fPIC", "-O2", "-std=c99", "-D_GNU_SOURCE", "-fvisibility=hidden"]
        command = [*c_compiler(), *flags]
    else:
        zig = cross.zig_command()
        command = [*zig, "cc", "-target", cross.CROSS_PLATFORMS[platform], *cross.ZIG_FLAGS]
        command += cross.ZIG_PLATFORM_FLAGS[platform]
    command += [*includes, "-o", str(target), *map(str, sources), *extra]
    subprocess.run(command, check=True, capture_output=True, text=True, cwd=out)
    return target


def stub_python(platform: str, out: Path) -> tuple[Path, str]:
    """A stub Python library for ``platform``: the file to link with, and the dependency it leaves."""
    out.mkdir(parents=True, exist_ok=True)
    source = out / "stub.c"
    source.write_text(STUB_PYTHON)
    if platform == "linux64":
        library = out / "libpython3.11.so"
        command = [*c_compiler(), "-shared", "-fPIC", "-Wl,-soname,libpython3.11.so.1.0", "-o", str(library)]
        subprocess.run([*command, str(source)], check=True, capture_output=True, text=True)
        return library, "libpython3.11.so.1.0"
    # the runtime's flags: zig builds its C runtime libraries once per set of them (a minute for MinGW)
    zig = [*cross.zig_command(), "cc", "-target", cross.CROSS_PLATFORMS[platform], *cross.ZIG_FLAGS]
    if platform == "win64":
        implib = out / "libpython311.dll.a"
        command = [*zig, "-o", str(out / "python311.dll"), str(source), f"-Wl,--out-implib,{implib}"]
        subprocess.run(command, check=True, capture_output=True, text=True, cwd=out)
        return implib, "python311.dll"
    framework = "/Library/Frameworks/Python.framework/Versions/3.11/Python"
    library = out / "libPython.dylib"  # the linker wants the extension; the dependency is the install name
    command = [*zig, f"-Wl,-install_name,{framework}", "-o", str(library), str(source)]
    subprocess.run(command, check=True, capture_output=True, text=True, cwd=out)
    return library, framework


@pytest.fixture(scope="module")
def runtimes(tmp_path_factory) -> dict[str, Path]:
    """The runtime compiled for linux64 and, with zig, for win64 and darwin64."""
    out = tmp_path_factory.mktemp("runtimes")
    built = {"linux64": compile_runtime(out)}
    if HAVE_ZIG:
        built.update({p: cross.cross_compile_runtime(p, out) for p in CROSS})
    return built


def test_expected_functions_are_the_linux_exports(runtimes):
    # the list derived from fmi2Functions.h is what the tested linux64 library exports
    expected = cross.fmi2_cosimulation_functions()
    out = subprocess.run(
        ["nm", "-D", "--defined-only", "--format=posix", str(runtimes["linux64"])],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    assert sorted(line.split()[0] for line in out.splitlines()) == list(expected)
    assert len(expected) == 34 and "fmi2DoStep" in expected and "fmi2GetStringStatus" in expected
    assert "fmi2SetTime" not in expected  # Model Exchange


def test_linux_runtime_passes(runtimes):
    assert cross.binary_problems(runtimes["linux64"], "linux64") == []


@pytest.mark.parametrize("platform", CROSS)
def test_cross_runtime_passes(runtimes, platform):
    require_zig()
    assert cross.binary_problems(runtimes[platform], platform) == []


def test_darwin_deployment_target(runtimes):
    require_zig()
    from macholib import mach_o
    from macholib.MachO import MachO

    header = MachO(str(runtimes["darwin64"])).headers[0]
    minos = [body.minos for command, body, _ in header.commands if command.cmd == mach_o.LC_BUILD_VERSION]
    assert minos == [0x000B0000]  # macOS 11.0, as CROSS_PLATFORMS asks


def test_runtime_binaries_builds_every_platform(tmp_path):
    require_zig()
    built = cross.runtime_binaries(tmp_path)
    assert sorted(built) == ["darwin64", "linux64", "win64"]
    assert all(path.is_file() for path in built.values())


PLATFORMS = ["linux64", *CROSS]


@pytest.mark.parametrize("platform", PLATFORMS)
def test_planted_missing_export_fails(tmp_path, platform):
    require_zig(platform)
    # a header whose fmi2CancelStep lost FMI2_Export: the library no longer exports it
    include = tmp_path / "include"
    include.mkdir()
    for header in fmi_headers().glob("fmi2*.h"):
        shutil.copy(header, include)
    text = (include / "fmi2Functions.h").read_text()
    planted = text.replace("FMI2_Export fmi2CancelStepTYPE", "fmi2CancelStepTYPE")
    assert planted != text
    (include / "fmi2Functions.h").write_text(planted)
    library = compile_for(platform, tmp_path / "build", RUNTIME_SOURCES, include=include)
    problems = cross.binary_problems(library, platform)
    assert problems == [
        f"{library.name} ({platform}): does not export 1 FMI 2.0 co-simulation function(s): fmi2CancelStep"
    ]


@pytest.mark.parametrize("platform", PLATFORMS)
def test_planted_python_library_fails(tmp_path, platform):
    require_zig(platform)
    # the runtime linked with a (stub) Python library, calling it directly, with an export of its own
    stub, dependency = stub_python(platform, tmp_path / "stub")
    planted = tmp_path / "planted.c"
    planted.write_text(PLANTED)
    library = compile_for(platform, tmp_path / "build", [*RUNTIME_SOURCES, planted], extra=[str(stub)])
    problems = cross.binary_problems(library, platform)
    prefix = f"{library.name} ({platform}): "
    assert problems == [
        prefix + "exports 1 symbol(s) besides the FMI 2.0 functions: mwip_planted",
        prefix + f"links a Python library at load time: {dependency}",
        prefix + "imports Python C-API symbols at load time: Py_IsInitialized",
    ]


def test_pythonfmu_stock_binaries_fail():
    import pythonfmu

    stock = Path(pythonfmu.__file__).parent / "resources" / "binaries"
    dll = cross.binary_problems(stock / "win64" / "pythonfmu-export.dll", "win64")
    assert any("links a Python library at load time: python3.dll" in p for p in dll), dll
    assert any("exports" in p and "besides the FMI 2.0 functions" in p for p in dll), dll
    so = cross.binary_problems(stock / "linux64" / "libpythonfmu-export.so", "linux64")
    assert any("imports Python C-API symbols" in p for p in so), so


@pytest.mark.parametrize("platform", ["linux64", "win64", "darwin64"])
def test_wrong_format_is_reported(runtimes, platform):
    other = runtimes["linux64"] if platform != "linux64" else Path(pytest.__file__)
    problems = cross.binary_problems(other, platform)
    assert len(problems) == 1 and ("not a" in problems[0] or "cannot read" in problems[0]), problems


def test_cross_compile_errors_are_one_line(tmp_path, monkeypatch):
    with pytest.raises(BuildError, match="no cross build for 'linux32'"):
        cross.cross_compile_runtime("linux32", tmp_path)
    monkeypatch.setattr(cross, "zig_command", lambda: None)
    assert not cross.zig_available()
    with pytest.raises(BuildError, match=r"needs zig: pip install ziglang") as info:
        cross.cross_compile_runtime("win64", tmp_path)
    assert "\n" not in str(info.value)


def test_zig_failure_is_one_line(tmp_path, monkeypatch):
    require_zig()
    broken = tmp_path / "broken.c"
    broken.write_text("int broken(void) { return undeclared; }\n")
    monkeypatch.setattr(cross, "RUNTIME_SOURCES", (broken,))
    with pytest.raises(BuildError, match=r"with zig failed: .*error.*undeclared") as info:
        cross.cross_compile_runtime("darwin64", tmp_path)
    assert "\n" not in str(info.value)


def test_fmus_ship_our_binaries_only(fmus, tmp_path):
    import pythonfmu

    stock = {p.read_bytes() for p in (Path(pythonfmu.__file__).parent / "resources" / "binaries").rglob("*.*")}
    assert stock  # pythonfmu-export.dll, libpythonfmu-export.so
    platforms = ["linux64", *(CROSS if HAVE_ZIG else [])]
    for fmu in sorted(fmus.glob("*.fmu")):
        with zipfile.ZipFile(fmu) as zf:
            binaries = sorted(n for n in zf.namelist() if n.startswith("binaries/") and not n.endswith("/"))
            assert binaries == sorted(f"binaries/{p}/{fmu.stem}.{EXTENSION[p]}" for p in platforms), fmu.name
            for name in binaries:
                data = zf.read(name)
                assert data not in stock, f"{fmu.name}: {name} is a pythonfmu stock binary"
                platform = name.split("/")[1]
                library = tmp_path / fmu.stem / name
                library.parent.mkdir(parents=True, exist_ok=True)
                library.write_bytes(data)
                assert cross.binary_problems(library, platform) == [], name
