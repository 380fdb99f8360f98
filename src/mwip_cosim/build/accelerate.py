"""The FMUs' compiled core: the same :mod:`mwip.core` modules, compiled by mypyc for the build interpreter.

Each FMU bundles its copy of :mod:`mwip` as Python source (``mwip_<model>_<tag>/``). When this
accelerator is on, the build compiles that copy's core modules (:data:`COMPILED_MODULES`) with
mypyc, in place: beside ``model.py`` lies ``model.cpython-311-x86_64-linux-gnu.so``, and one shared
library in the package, ``mwip_<model>_<tag>/_compiled__mypyc.cpython-311-x86_64-linux-gnu.so``
(:data:`LIBRARY`), holds the compiled code of them all.
Python's importer takes an extension module before the source of the same name only where the
extension's suffix is one of its own (``importlib.machinery.EXTENSION_SUFFIXES``): the build
interpreter's version, ABI and platform. Every other Python (another version, another platform
of the cross-built runtimes) imports the ``.py`` files beside it, the same source. There is no
second implementation: the compiled modules are compiled from the bundled files themselves, and
``tests/test_accelerate.py`` shows the two bit-identical.

Each compiled module imports the shared library by its full name. mypyc would name it by a hash of
the module names, as a top-level module, which only ``sys.path`` could find; the build names it as a
module of the FMU's package instead (mypyc's group name, which needs mypy 1.17), found through the
package as every other module of the FMU is, and unique as the package's name is: one library per FMU
and build. (mypyc derives the ``__file__`` of a compiled module that another one imports first from its
library's folder, as if that were the import root: such a ``__file__`` names the package twice. Nothing
reads it; the tracebacks of compiled code name the sources.)

Floating point: mypyc turns the float arithmetic into C doubles, operation for operation. The C
compiler is told not to contract ``a*b + c`` into a fused multiply-add (``-ffp-contract=off``),
which would round once instead of twice and break the bit identity with CPython.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mwip_cosim.build.native import BuildError

#: The modules of :mod:`mwip` compiled into the FMUs: the core, and the adapters' fast paths. The
#: adapters' classes in :mod:`mwip.fmi` subclass pythonfmu's and stay Python; :mod:`mwip.core.validation`
#: runs once, at initialization.
COMPILED_MODULES = (
    "core/params",
    "core/surface",
    "core/model",
    "core/observer",
    "core/control",
    "core/components",
    "fmi/fast",
)

#: The shared library of the compiled modules, a module of the FMU's package (mypyc's group name,
#: to which mypyc adds ``__mypyc``).
LIBRARY = "_compiled"

#: The oldest mypy whose mypyc takes a group name (:data:`LIBRARY`).
OLDEST_MYPY = (1, 17)

#: The build script of the compile: mypyc's own (``python -m mypyc``), with the group name.
SETUP = """from setuptools import setup

from mypyc.build import mypycify

setup(
    name="mwip_compiled_core",
    ext_modules=mypycify({paths!r}, opt_level={opt_level!r}, debug_level={debug_level!r}, group_name={group!r}),
)
"""

#: Environment variable that switches the accelerator off (``0``): the FMUs bundle the sources only.
ENVIRONMENT = "MWIP_COSIM_ACCELERATE"

#: C flags of the compile: no fused multiply-add, so that the compiled arithmetic rounds as CPython's does.
CFLAGS = "-ffp-contract=off"


def mypyc_version() -> str | None:
    """The mypy (mypyc) version that would compile the core, or None if it is not installed.

    Returns
    -------
    str or None
        E.g. ``"1.20.2"``.
    """
    try:
        import mypyc  # noqa: F401 - only whether it imports
    except ImportError:
        return None
    from importlib.metadata import version

    return version("mypy")


def accelerator_mode() -> str:
    """What the next build bundles: ``"mypyc <version> for <suffix>"``, or why the core stays pure Python.

    Returns
    -------
    str
        ``"mypyc 1.20.2 for .cpython-311-x86_64-linux-gnu.so (-O1 -ffp-contract=off)"``,
        ``"off (MWIP_COSIM_ACCELERATE=0)"``, ``"off (mypyc is not installed)"`` or, where the build's
        Python has no C headers (``Python.h``, which the compiled modules need), ``"off (Python's C
        headers are not installed: ...)"``. It is part of the
        FMUs' source tag: FMUs compiled otherwise have other package names.
    """
    if os.environ.get(ENVIRONMENT, "1") == "0":
        return f"off ({ENVIRONMENT}=0)"
    version = mypyc_version()
    if version is None:
        return "off (mypyc is not installed)"
    if tuple(int(part) for part in version.split(".")[:2]) < OLDEST_MYPY:
        return f"off (mypy {version} is older than {'.'.join(map(str, OLDEST_MYPY))}, whose mypyc takes a group name)"
    headers = Path(sysconfig.get_paths()["include"]) / "Python.h"
    if not headers.is_file():
        return f"off (Python's C headers are not installed: no {headers})"
    return f"mypyc {version} for {extension_suffix()} ({' '.join(compile_flags())})"


def compile_flags() -> tuple[str, str]:
    """The optimisation level mypyc gives the C compiler and the flags added to it.

    Returns
    -------
    tuple of str
        ``("-O1", CFLAGS)`` by default; ``MYPYC_OPT_LEVEL`` sets the level.
    """
    return (f"-O{os.environ.get('MYPYC_OPT_LEVEL', '1')}", CFLAGS)


def extension_suffix() -> str:
    """The file suffix of the build interpreter's extension modules (``.cpython-311-x86_64-linux-gnu.so``).

    Returns
    -------
    str
        The suffix.
    """
    return sysconfig.get_config_var("EXT_SUFFIX")


def compile_core(staging: Path, package: str) -> Path:
    """Compile the core modules of the bundled copy ``staging/package`` in place with mypyc.

    Parameters
    ----------
    staging : pathlib.Path
        The build's staging directory; ``staging/package`` is the FMU's copy of :mod:`mwip`.
    package : str
        That copy's name, ``mwip_<model>_<tag>``.

    Returns
    -------
    pathlib.Path
        mypyc's shared library, in the package (:data:`LIBRARY`); the per-module extensions are beside
        their sources.

    Raises
    ------
    BuildError
        If mypyc or the C compiler fails; the message ends with mypyc's output.
    """
    sources = [f"{package}/{name}.py" for name in COMPILED_MODULES]
    # Its build directory (C sources, objects) is mypyc's own; only the extensions are kept.
    env = {
        **os.environ,
        # Ours only, not the user's CFLAGS: one with -ffast-math would compile other arithmetic under the
        # same source tag.
        "CFLAGS": compile_flags()[1],
        "MYPY_CACHE_DIR": "build/.mypy",
    }
    build = staging / "build"
    build.mkdir(exist_ok=True)
    # An explicit, empty mypy configuration: a user's (~/.config/mypy/config) must not change the build.
    config = build / "mypy.ini"
    config.write_text("[mypy]\n")
    setup = build / "setup.py"
    setup.write_text(
        SETUP.format(
            paths=["--config-file", str(config), *sources],
            # The generated C calls the C API: gcc -O1 runs it as fast as -O3 here, in two thirds of the compile.
            opt_level=compile_flags()[0][2:],
            debug_level=os.environ.get("MYPYC_DEBUG_LEVEL", "0"),
            group=f"{package}.{LIBRARY}",
        )
    )
    done = subprocess.run(
        [sys.executable, str(setup), "build_ext", "--inplace"],
        cwd=staging,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    shutil.rmtree(build, ignore_errors=True)
    if done.returncode != 0:
        output = (done.stdout + done.stderr).strip().splitlines()
        raise BuildError(
            f"{package}: mypyc failed ({done.returncode}; {ENVIRONMENT}=0 builds without the compiled core): "
            + " | ".join(output[-8:])
        )
    suffix = extension_suffix()
    missing = [name for name in COMPILED_MODULES if not (staging / package / f"{name}{suffix}").is_file()]
    library = staging / package / f"{LIBRARY}__mypyc{suffix}"
    if missing or not library.is_file():
        raise BuildError(f"{package}: mypyc left no extension for {missing or 'its shared library'}")
    stray = [p.name for p in staging.iterdir() if p.name.endswith(suffix)]
    if stray:
        raise BuildError(f"{package}: mypyc left extensions outside the package, which no FMU import finds: {stray}")
    return library


def bundled_accelerator(names: list[str]) -> str:
    """What an FMU's Python runs, from the names of its members: for its build's Python, the other ones.

    Parameters
    ----------
    names : list of str
        The FMU's member names (``zipfile.ZipFile.namelist``).

    Returns
    -------
    str
        One sentence for the FMU's page.
    """
    suffixes = sorted(
        {n.split("/core/components", 1)[1] for n in names if "/core/components." in n and not n.endswith(".py")}
    )
    if not suffixes:
        return "pure Python: the bundled sources of mwip.core, for every Python"
    return (
        f"mypyc-compiled mwip.core for the Python whose extensions end in {', '.join(suffixes)} (the build's); "
        "every other Python runs the bundled sources of the same modules"
    )


def compile_cores(stages: list[tuple[Path, str]]) -> list[Path]:
    """:func:`compile_core` of several FMUs' copies at once, one compile per core of the machine.

    Parameters
    ----------
    stages : list of (pathlib.Path, str)
        Per FMU, its staging folder and its package's name (``staging/package``); each folder its own,
        since a compile writes in it.

    Returns
    -------
    list of pathlib.Path
        Per FMU, :func:`compile_core`'s shared library.

    Raises
    ------
    BuildError
        The first compile that failed.
    """
    with ThreadPoolExecutor(max_workers=max(1, min(len(stages), os.cpu_count() or 1))) as pool:
        return list(pool.map(lambda stage: compile_core(*stage), stages))
