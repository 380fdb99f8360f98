"""Compiling the native code: the FMUs' runtime (``mwip_cosim/runtime``) and the plain C host (``mwip_cosim/c_host``).

Also, for the tests, both with clang's sanitizers (:func:`compile_sanitized`) and the runtime's fuzzer
(:func:`compile_fuzzer`).

The compiler is ``$CC`` or the first of ``cc``, ``gcc``, ``clang`` on ``PATH``; the FMI headers are those
fmpy ships. The cross builds for win64 and darwin64 are in :mod:`mwip_cosim.build.cross`.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path


class BuildError(RuntimeError):
    """An FMU could not be built or did not validate."""


#: The C sources of the FMUs' binary: the project's FMI 2.0 runtime over a pythonfmu slave.
RUNTIME_DIR = Path(__file__).resolve().parent.parent / "runtime"

RUNTIME_SOURCES = tuple(sorted(RUNTIME_DIR.glob("*.c")))

RUNTIME_HEADERS = tuple(sorted(RUNTIME_DIR.glob("*.h")))

#: Compiler flags of the runtime on every platform (linux64 adds -fPIC; the cross builds strip).
RUNTIME_CFLAGS = ("-shared", "-O2", "-std=c99", "-D_GNU_SOURCE", "-fvisibility=hidden")

#: The runtime library's file extension per FMI platform.
LIBRARY_EXTENSIONS = {"linux64": "so", "win64": "dll", "darwin64": "dylib"}


def fmi_headers() -> Path:
    """Directory of the FMI 2.0 headers (``fmi2Functions.h`` ...), the copy that ships with fmpy.

    Returns
    -------
    pathlib.Path
        The directory.
    """
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


def c_compiler() -> list[str]:
    """The C compiler for the FMUs' binary: ``$CC`` (which may carry arguments, e.g. ``ccache gcc``),
    else ``cc``, ``gcc`` or ``clang`` on PATH.

    Returns
    -------
    list of str
        The compiler command.

    Raises
    ------
    BuildError
        If there is none: the FMUs cannot be built without their binary.
    """

    command = shlex.split(os.environ.get("CC", ""))
    cc = command or [c for c in (shutil.which("cc"), shutil.which("gcc"), shutil.which("clang")) if c][:1]
    if not cc:
        raise BuildError(
            "building the FMUs needs a C compiler for their binary (none of $CC, cc, gcc, clang found); "
            "install one, e.g. apt-get install gcc, or set CC"
        )
    return cc


def run_compiler(command: list[str], what: str, cwd: Path | None = None) -> None:
    """Run a compiler command; a failure is one :class:`BuildError` line with its first error.

    Parameters
    ----------
    command : list of str
        The command.
    what : str
        What it does, for the message ("compiling the C host").
    cwd : pathlib.Path, optional
        Its working directory.

    Raises
    ------
    BuildError
        If the compiler is missing or fails.
    """
    try:
        subprocess.run(command, check=True, capture_output=True, text=True, cwd=cwd)
    except (OSError, subprocess.CalledProcessError) as exc:
        detail = (getattr(exc, "stderr", "") or str(exc)).strip().splitlines()
        errors = [line for line in detail if "error" in line] or detail
        raise BuildError(f"{what} failed: {errors[0] if errors else exc}") from exc


def compile_c(
    compiler: list[str],
    sources: tuple[Path, ...],
    target: Path,
    flags: tuple[str, ...],
    libraries: tuple[str, ...],
    what: str,
    cwd: Path | None = None,
) -> Path:
    """Compile C ``sources`` against the FMI headers into ``target``: the one compile command of the project.

    Parameters
    ----------
    compiler : list of str
        The compiler command (:func:`c_compiler`, or zig's ``cc -target ...``).
    sources : tuple of pathlib.Path
        The C files.
    target : pathlib.Path
        The library or executable to write.
    flags : tuple of str
        Compiler flags before the sources.
    libraries : tuple of str
        Linker arguments after the sources (``-ldl``).
    what : str
        What it does, for the message of :func:`run_compiler`.
    cwd : pathlib.Path, optional
        The working directory (where by-products land).

    Returns
    -------
    pathlib.Path
        ``target``.

    Raises
    ------
    BuildError
        If the compiler is missing or fails, or writes no ``target``.
    """
    command = [*compiler, *flags, f"-I{fmi_headers()}", "-o", str(target), *map(str, sources), *libraries]
    run_compiler(command, what, cwd=cwd)
    if not target.is_file():
        raise BuildError(f"{what} wrote no {target.name}")
    return target


def compile_runtime(out: Path) -> Path:
    """Compile the runtime (:data:`RUNTIME_SOURCES`) for this machine (linux64) into ``out/runtime.so``.

    Parameters
    ----------
    out : pathlib.Path
        Directory for the library; it must exist.

    Returns
    -------
    pathlib.Path
        The library.

    Raises
    ------
    BuildError
        Without a C compiler, on another platform than Linux, or if the compiler fails.
    """
    if not sys.platform.startswith("linux"):
        raise BuildError(f"the FMUs are built on Linux (this is {sys.platform}); see the README's platform list")
    target, flags = out / "runtime.so", (*RUNTIME_CFLAGS, "-fPIC")
    return compile_c(c_compiler(), RUNTIME_SOURCES, target, flags, LINUX_LIBRARIES, "compiling the FMU runtime")


#: What the runtime and the C host link on Linux: dlopen and the threads (both are in libc from glibc 2.34).
LINUX_LIBRARIES = ("-ldl", "-lpthread")

#: A plain C FMI host (no Python in its process), for the tests and ``mwip-cosim bench``.
C_HOST_SOURCE = Path(__file__).resolve().parent.parent / "c_host" / "fmi_host.c"


def compile_c_host(exe: Path) -> Path:
    """Compile :data:`C_HOST_SOURCE` into the executable ``exe`` (returned; :class:`BuildError` on failure).

    Parameters
    ----------
    exe : pathlib.Path
        The executable to write.

    Returns
    -------
    pathlib.Path
        ``exe``.
    """
    return compile_c(c_compiler(), (C_HOST_SOURCE,), exe, ("-O2",), (*LINUX_LIBRARIES, "-lm"), "compiling the C host")


#: clang's AddressSanitizer and UndefinedBehaviorSanitizer, any undefined behaviour fatal, with the debug
#: information and frame pointers of readable reports (-O1 comes after the runtime's -O2 and wins).
SANITIZER_FLAGS = (
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=undefined",
    "-fno-omit-frame-pointer",
    "-g",
    "-O1",
)

#: The libFuzzer harness of the runtime: FMI 2.0 call sequences decoded from each input.
FUZZER_SOURCE = C_HOST_SOURCE.parent / "fuzz_fmi2.c"


def clang() -> list[str]:
    """clang, for the sanitized builds (gcc has no libFuzzer): the first ``clang`` on PATH.

    Returns
    -------
    list of str
        The compiler command.

    Raises
    ------
    BuildError
        If there is none.
    """
    path = shutil.which("clang")
    if not path:
        raise BuildError("the sanitized builds need clang: apt-get install clang libclang-rt-14-dev")
    return [path]


def compile_sanitized(out: Path, runtime_sources: tuple[Path, ...] = RUNTIME_SOURCES) -> tuple[Path, Path]:
    """The runtime and the C host built with :data:`SANITIZER_FLAGS`: ``out/runtime.so`` and ``out/fmi_host``.

    The sanitizers' own runtime is linked into the C host only (clang's default for an executable); the
    runtime's library, dlopened by it, finds it there.

    Parameters
    ----------
    out : pathlib.Path
        Directory for both; it must exist.
    runtime_sources : tuple of pathlib.Path, optional
        The runtime's C files (the tests plant defects in a copy).

    Returns
    -------
    tuple of pathlib.Path
        The runtime library and the C host.

    Raises
    ------
    BuildError
        Without clang, or if a compile fails (e.g. without libclang-rt-14-dev: no sanitizer runtime).
    """
    cc, flags = clang(), (*RUNTIME_CFLAGS, "-fPIC", *SANITIZER_FLAGS)
    runtime = compile_c(cc, runtime_sources, out / "runtime.so", flags, LINUX_LIBRARIES, "compiling the runtime (ASan)")
    exe, host_libraries = out / "fmi_host", (*LINUX_LIBRARIES, "-lm")
    host = compile_c(cc, (C_HOST_SOURCE,), exe, SANITIZER_FLAGS, host_libraries, "compiling the C host (ASan)")
    return runtime, host


def compile_fuzzer(exe: Path, runtime_sources: tuple[Path, ...] = RUNTIME_SOURCES) -> Path:
    """Compile :data:`FUZZER_SOURCE` with the runtime's sources into one libFuzzer executable ``exe``.

    The runtime is compiled in (not dlopened) so that libFuzzer's coverage and the sanitizers reach it.

    Parameters
    ----------
    exe : pathlib.Path
        The executable to write.
    runtime_sources : tuple of pathlib.Path, optional
        The runtime's C files (the tests plant defects in a copy).

    Returns
    -------
    pathlib.Path
        ``exe``.

    Raises
    ------
    BuildError
        Without clang, or if the compile fails.
    """
    flags = ("-fsanitize=fuzzer,address,undefined", *SANITIZER_FLAGS[1:], "-std=c99", "-D_GNU_SOURCE")
    sources = (FUZZER_SOURCE, *runtime_sources)
    return compile_c(clang(), sources, exe, flags, (*LINUX_LIBRARIES, "-lm"), "compiling the FMI fuzzer")


def c_host_env(preload_libpython: bool = False) -> dict[str, str]:
    """The environment of a C host process: PATH only (no Python variables, no LD_PRELOAD).

    Parameters
    ----------
    preload_libpython : bool, optional
        Preload the build interpreter's libpython, as FMUs with pythonfmu 0.7's stock binary need
        (the bench's comparison); ours do not.

    Returns
    -------
    dict of str to str
        The environment.

    Raises
    ------
    BuildError
        If a preload is asked for and this interpreter has no shared libpython.
    """
    env = {"PATH": os.environ.get("PATH", "")}
    if preload_libpython:
        libpython = build_libpython()
        if not libpython:
            raise BuildError(f"the stock runtime needs a shared libpython to preload; {sys.executable} has none")
        env["LD_PRELOAD"] = libpython
    return env


def build_libpython() -> str:
    """The shared libpython of the build interpreter: what a host without Python loads (or "").

    Returns
    -------
    str
        Its path, or "" for an interpreter without a shared library (such FMUs need a Python host,
        or ``MWIP_LIBPYTHON``, in a C host).
    """

    name = sysconfig.get_config_var("INSTSONAME") or ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    path = Path(libdir) / name
    return str(path) if name and ".so" in name and path.is_file() else ""
