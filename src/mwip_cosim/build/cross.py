"""The FMUs' runtime for win64 and darwin64 (x86_64), cross-compiled with zig, and checked here.

Every platform an FMU lists has a binary built from the one source of the runtime
(:data:`~.build.RUNTIME_SOURCES`): linux64 with the machine's C compiler
(:func:`~.build.compile_runtime`), win64 and darwin64 with zig's C compiler when zig is there
(``pip install .[cross]``: the ``ziglang`` package, run as ``python -m ziglang cc``). A platform
that cannot be built is not listed; pythonfmu's stock binaries never ship.

linux64 is run everywhere in the suite, win64 under Wine with the official Windows CPython
(``tests/test_windows.py``, which also runs the C host built for win64 by :func:`cross_compile_c_host`),
darwin64 nowhere. Of the two cross builds, what can be checked without running them is checked
(:func:`binary_problems`), and the same check runs on linux64: the file is an x86-64 shared library
of its platform; it exports every FMI 2.0 co-simulation function (:func:`fmi2_cosimulation_functions`)
and nothing else; and it links no Python library at load time (no libpython, ``python3*.dll`` or
``Python.framework`` among its dependencies, no Python symbol imported): the runtime finds the
interpreter at run time (``python_abi.c``). Linux: ``nm -D`` and ``objdump -p``; Windows (PE):
``objdump -p``; macOS (Mach-O): :mod:`macholib` and the export trie.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

from mwip_cosim.build.native import (
    LIBRARY_EXTENSIONS,
    RUNTIME_CFLAGS,
    RUNTIME_SOURCES,
    C_HOST_SOURCE,
    BuildError,
    compile_c,
    compile_runtime,
    fmi_headers,
)

#: Cross-compiled platforms: FMI platform to zig target. darwin64 is built for macOS 11 and later (an
#: explicit deployment target: zig's default is its own newest macOS, 15 for zig 0.17).
CROSS_PLATFORMS = {"win64": "x86_64-windows-gnu", "darwin64": "x86_64-macos.11.0"}

#: File name of the compiled runtime per platform (the FMU renames it ``<modelIdentifier>.<ext>``).
LIBRARY_NAMES = {platform: f"runtime.{ext}" for platform, ext in LIBRARY_EXTENSIONS.items()}

#: Exported symbols the toolchain adds to a library by itself, by their C names: zig's Mach-O linker
#: exports the image's header symbols (``__mh_dylib_header``, ``___dso_handle``) whatever it is told
#: (``-exported_symbols_list`` too). Data symbols, not functions: no host looks them up.
PLATFORM_EXPORTS: dict[str, frozenset[str]] = {
    "linux64": frozenset(),
    "win64": frozenset(),
    "darwin64": frozenset({"_mh_dylib_header", "__dso_handle"}),
}

#: zig cc flags besides the target: those of :func:`~.build.compile_runtime` (no ``-fPIC``: PE and
#: Mach-O x86_64 code is position independent anyway), stripped (``-s``: no PDB or symbol table).
ZIG_FLAGS = (*RUNTIME_CFLAGS, "-s")

#: Extra linker flags per cross platform: the dylib's install name is not the build directory.
ZIG_PLATFORM_FLAGS = {"win64": (), "darwin64": ("-Wl,-install_name,@rpath/runtime.dylib",)}

#: The sections of ``fmi2Functions.h`` whose functions a co-simulation FMU exports.
COSIMULATION_SECTIONS = ("Common Functions", "Functions for FMI2 for Co-Simulation")


def fmi2_cosimulation_functions(header: Path | None = None) -> tuple[str, ...]:
    """The functions of the FMI 2.0 co-simulation API, as declared in ``fmi2Functions.h``.

    The ``FMI2_Export`` declarations of the sections "Common Functions" and "Functions for FMI2 for
    Co-Simulation" (not those of Model Exchange): what every binary of a co-simulation FMU exports.

    Parameters
    ----------
    header : pathlib.Path, optional
        The header; by default fmpy's copy (:func:`~.build.fmi_headers`).

    Returns
    -------
    tuple of str
        The function names, sorted.

    Raises
    ------
    BuildError
        If the header declares none (not the FMI 2.0 header).
    """
    header = header or fmi_headers() / "fmi2Functions.h"
    section, names = None, set()
    for line in header.read_text().splitlines():
        heading = line.strip()
        if heading == "Common Functions" or heading.startswith("Functions for FMI2 for"):
            section = heading
        match = re.match(r"\s*FMI2_Export\s+\w+TYPE\s+(fmi2\w+)\s*;", line)
        if match and section in COSIMULATION_SECTIONS:
            names.add(match.group(1))
    if not names:
        raise BuildError(f"{header} declares no FMI 2.0 co-simulation function")
    return tuple(sorted(names))


def zig_command() -> list[str] | None:
    """The command that runs zig: ``python -m ziglang`` if the package is installed, else ``zig`` on PATH.

    Returns
    -------
    list of str or None
        The command, or None without zig.
    """
    if importlib.util.find_spec("ziglang") is not None:
        return [sys.executable, "-m", "ziglang"]
    zig = shutil.which("zig")
    return [zig] if zig else None


def zig_available() -> bool:
    """Whether zig is there to cross-compile the runtime (:func:`zig_command`).

    Returns
    -------
    bool
        True with zig.
    """
    return zig_command() is not None


def cross_compile_runtime(platform: str, out: Path) -> Path:
    """Compile the runtime for ``platform`` with zig into ``out/<platform>/runtime.<dll|dylib>``.

    The same sources and flags as :func:`~.build.compile_runtime`; the first build for a platform
    fills zig's cache (about a minute for win64, the MinGW C runtime), later ones take seconds.

    Parameters
    ----------
    platform : str
        A key of :data:`CROSS_PLATFORMS`: ``win64`` or ``darwin64``.
    out : pathlib.Path
        Directory for the library (zig writes its by-products, e.g. an import library, beside it).

    Returns
    -------
    pathlib.Path
        The library, named as :data:`LIBRARY_NAMES` says.

    Raises
    ------
    BuildError
        If the platform is not one of :data:`CROSS_PLATFORMS`, zig is missing, or it fails.
    """
    if platform not in CROSS_PLATFORMS:
        raise BuildError(f"no cross build for {platform!r}; known: {', '.join(CROSS_PLATFORMS)}")
    zig = zig_command()
    if zig is None:
        raise BuildError(
            f"cross-compiling the runtime for {platform} needs zig: pip install ziglang (the 'cross' extra)"
        )
    directory = Path(out) / platform
    directory.mkdir(parents=True, exist_ok=True)
    return compile_c(
        [*zig, "cc", "-target", CROSS_PLATFORMS[platform]],
        RUNTIME_SOURCES,
        directory / LIBRARY_NAMES[platform],
        (*ZIG_FLAGS, *ZIG_PLATFORM_FLAGS[platform]),
        (),
        f"cross-compiling the FMU runtime for {platform} with zig",
        cwd=directory,
    )


def cross_compile_c_host(exe: Path, platform: str = "win64") -> Path:
    """Compile the plain C host (:data:`~.build.C_HOST_SOURCE`) for ``platform`` with zig, into ``exe``.

    The same source as the linux64 host (:func:`~.build.compile_c_host`); on Windows it loads
    ``binaries/win64/<id>.dll`` with LoadLibrary; zig links MinGW's winpthreads statically, so
    that the executable needs only the system's DLLs (the UCRT and kernel32).

    Parameters
    ----------
    exe : pathlib.Path
        The executable to write (``fmi_host.exe``).
    platform : str, optional
        ``win64`` (the only one with a host built: darwin64 cannot be run here).

    Returns
    -------
    pathlib.Path
        ``exe``.

    Raises
    ------
    BuildError
        For another platform, without zig, or if it fails.
    """
    if platform != "win64":
        raise BuildError(f"no C host is built for {platform!r}; only for win64")
    zig = zig_command()
    if zig is None:
        raise BuildError("cross-compiling the C host for win64 needs zig: pip install ziglang (the 'cross' extra)")
    command = [*zig, "cc", "-target", CROSS_PLATFORMS[platform]]
    what = f"cross-compiling the C host for {platform} with zig"
    return compile_c(command, (C_HOST_SOURCE,), Path(exe), ("-O2",), (), what, cwd=Path(exe).parent)


class _UnreadableError(Exception):
    """A binary-inspection tool could not read the file: a problem of the file."""


def _run(command: list[str]) -> str:
    """Output of a binary-inspection tool; BuildError if it is missing, _UnreadableError if it fails."""
    try:
        return subprocess.run(command, check=True, capture_output=True, text=True).stdout
    except OSError as exc:
        raise BuildError(f"{command[0]} is needed to check the binary (GNU binutils): {exc}") from exc
    except subprocess.CalledProcessError as exc:
        detail = exc.stderr.strip().splitlines()
        raise _UnreadableError(f"{' '.join(command[:-1])} cannot read it: {detail[-1] if detail else exc}") from exc


def _elf(path: Path) -> tuple[list[str], set[str], list[str], set[str]]:
    """linux64: format problems, exports, NEEDED libraries, undefined symbols."""
    with path.open("rb") as f:
        head = f.read(20)
    problems = []
    if len(head) < 20 or head[:4] != b"\x7fELF" or head[4] != 2 or head[5] != 1:
        problems.append("not a 64-bit little-endian ELF file")
    else:
        e_type, e_machine = struct.unpack_from("<HH", head, 16)
        if e_type != 3 or e_machine != 62:
            problems.append(f"not an x86-64 shared object (ELF type {e_type}, machine {e_machine})")
    if problems:
        return problems, set(), [], set()

    def symbols(option: str) -> set[str]:
        lines = _run(["nm", "-D", option, "--format=posix", str(path)]).splitlines()
        return {line.split()[0].split("@")[0] for line in lines if line.strip()}

    needed = re.findall(r"^\s*NEEDED\s+(\S+)", _run(["objdump", "-p", str(path)]), re.MULTILINE)
    return problems, symbols("--defined-only"), needed, symbols("--undefined-only")


def _pe(path: Path) -> tuple[list[str], set[str], list[str], set[str]]:
    """win64: format problems, exports, imported DLLs, imported symbols (``objdump -p``)."""
    with path.open("rb") as f:
        if f.read(2) != b"MZ":
            return ["not a PE file"], set(), [], set()
    text = _run(["objdump", "-p", str(path)])
    problems = []
    if not re.search(r"file format pei-x86-64", text):
        problems.append("not a PE32+ x86-64 file")
    elif not re.search(r"^Characteristics .*\n(?:\t.*\n)*?\tDLL$", text, re.MULTILINE):
        problems.append("not a DLL (PE characteristics)")
    exports, dlls, imports = set(), [], set()
    in_names = in_imports = False
    for line in text.splitlines():
        if line.startswith("[Ordinal/Name Pointer] Table"):
            in_names = True
            continue
        if in_names:
            match = re.match(r"\s*\[\s*\d+\]\s+(\S+)", line)
            if match:
                exports.add(match.group(1))
                continue
            in_names = False
        match = re.match(r"\s*DLL Name:\s*(\S+)", line)
        if match:
            dlls.append(match.group(1))
            in_imports = True
            continue
        if line.startswith("The "):  # the next table
            in_imports = False
        elif in_imports:
            match = re.match(r"\t[0-9a-f]+\t\s*\d+\s+(\S+)$", line)
            if match:
                imports.add(match.group(1))
    return problems, exports, dlls, imports


def _uleb128(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, pos


def _export_trie(trie: bytes) -> set[str]:
    """The symbol names of a Mach-O export trie (every node with terminal information)."""
    names, stack, seen = set(), [(0, b"")], set()
    while stack:
        offset, prefix = stack.pop()
        if offset in seen or offset >= len(trie):
            continue
        seen.add(offset)
        size, pos = _uleb128(trie, offset)
        if size:
            names.add(prefix.decode())
        pos += size
        children = trie[pos]
        pos += 1
        for _ in range(children):
            end = trie.index(b"\0", pos)
            edge = trie[pos:end]
            child, pos = _uleb128(trie, end + 1)
            stack.append((child, prefix + edge))
    return names


def _macho(path: Path) -> tuple[list[str], set[str], list[str], set[str]]:
    """darwin64: format problems, exports (export trie), dylibs loaded, undefined symbols (macholib)."""
    from macholib import mach_o
    from macholib.MachO import MachO
    from macholib.SymbolTable import SymbolTable

    try:
        macho = MachO(str(path))
    except Exception as exc:  # macholib raises ValueError, struct.error ... on a non-Mach-O file
        return [f"not a Mach-O file ({exc})"], set(), [], set()
    problems = []
    headers = [h for h in macho.headers if mach_o.CPU_TYPE_NAMES.get(h.header.cputype) == "x86_64"]
    if not headers:
        return ["no x86_64 code in the Mach-O file"], set(), [], set()
    header = headers[0]
    if header.header.filetype != mach_o.MH_DYLIB:
        problems.append(f"not a dynamic library (Mach-O file type {header.header.filetype})")
    load = (
        mach_o.LC_LOAD_DYLIB,
        mach_o.LC_LOAD_WEAK_DYLIB,
        mach_o.LC_REEXPORT_DYLIB,
        mach_o.LC_LAZY_LOAD_DYLIB,
        mach_o.LC_LOAD_UPWARD_DYLIB,
    )
    dylibs, trie = [], None
    raw = path.read_bytes()
    for command, body, data in header.commands:
        if command.cmd in load:
            dylibs.append(data.rstrip(b"\0").decode())
        elif command.cmd in (mach_o.LC_DYLD_INFO, mach_o.LC_DYLD_INFO_ONLY) and body.export_size:
            start = header.offset + body.export_off
            trie = raw[start : start + body.export_size]
        elif command.cmd == mach_o.LC_DYLD_EXPORTS_TRIE and body.datasize:
            start = header.offset + body.dataoff
            trie = raw[start : start + body.datasize]
    exports = {name.removeprefix("_") for name in _export_trie(trie)} if trie else set()
    undefined = {name.decode().removeprefix("_") for _, name in SymbolTable(macho, header).undefsyms}
    return problems, exports, dylibs, undefined


def _is_python_library(name: str) -> bool:
    base = re.split(r"[/\\]", name)[-1].lower()
    return (
        "libpython" in base
        or re.fullmatch(r"python\d*(_d)?\.dll", base) is not None
        or "python.framework" in name.lower()
        or base == "python"
    )


def _listing(names: list[str], limit: int = 10) -> str:
    return ", ".join(names[:limit]) + (f" ... ({len(names)} in all)" if len(names) > limit else "")


def binary_problems(path: Path, platform: str) -> list[str]:
    """What is wrong with a compiled runtime for ``platform`` (empty: nothing), checked without running it.

    The file must be an x86-64 shared library of the platform (ELF, PE DLL, Mach-O dylib); export
    every function of :func:`fmi2_cosimulation_functions` and nothing else (besides
    :data:`PLATFORM_EXPORTS`); and link no Python library at load time: no libpython,
    ``python3*.dll`` or ``Python.framework`` among its load-time dependencies, and no Python C-API
    symbol (``Py*``, ``_Py*``) among its imports.

    Parameters
    ----------
    path : pathlib.Path
        The library.
    platform : str
        ``linux64`` (read with ``nm -D`` and ``objdump -p``), ``win64`` (``objdump -p``) or
        ``darwin64`` (:mod:`macholib`).

    Returns
    -------
    list of str
        The problems, one sentence each.

    Raises
    ------
    BuildError
        If the platform is unknown, or a tool the check needs (``nm``, ``objdump``, ``macholib``) is
        missing.
    """
    readers = {"linux64": _elf, "win64": _pe, "darwin64": _macho}
    if platform not in readers:
        raise BuildError(f"no binary check for {platform!r}; known: {', '.join(readers)}")
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    if platform == "darwin64" and importlib.util.find_spec("macholib") is None:
        raise BuildError("checking a darwin64 binary needs macholib: pip install macholib (the 'cross' extra)")
    try:
        problems, exports, dependencies, imports = readers[platform](path)
    except _UnreadableError as exc:
        problems = [str(exc)]
    if problems:
        return [f"{path.name} ({platform}): {p}" for p in problems]
    expected = set(fmi2_cosimulation_functions())
    missing = sorted(expected - exports)
    extra = sorted(exports - expected - PLATFORM_EXPORTS[platform])
    python_libraries = [d for d in dependencies if _is_python_library(d)]
    python_symbols = sorted(s for s in imports if re.match(r"_?Py[A-Z_]", s))
    if missing:
        problems.append(f"does not export {len(missing)} FMI 2.0 co-simulation function(s): {', '.join(missing)}")
    if extra:
        problems.append(f"exports {len(extra)} symbol(s) besides the FMI 2.0 functions: {_listing(extra)}")
    if python_libraries:
        problems.append(f"links a Python library at load time: {_listing(python_libraries)}")
    if python_symbols:
        problems.append(f"imports Python C-API symbols at load time: {_listing(python_symbols)}")
    return [f"{path.name} ({platform}): {p}" for p in problems]


def runtime_binaries(out: Path) -> dict[str, Path]:
    """The runtime for every platform that can be built here, each checked by :func:`binary_problems`.

    linux64 always (:func:`~.build.compile_runtime`); win64 and darwin64 when zig is available
    (:func:`cross_compile_runtime`).

    Parameters
    ----------
    out : pathlib.Path
        Directory for the libraries.

    Returns
    -------
    dict of str to pathlib.Path
        Platform to library, for :func:`~.build.install_runtime`.

    Raises
    ------
    BuildError
        If a compiler fails, or a library fails its check.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    binaries = {"linux64": compile_runtime(out)}
    if zig_available():
        for platform in CROSS_PLATFORMS:
            binaries[platform] = cross_compile_runtime(platform, out)
    problems = [p for platform, library in binaries.items() for p in binary_problems(library, platform)]
    if problems:
        raise BuildError("the FMU runtime failed its binary check: " + "; ".join(problems))
    return binaries
