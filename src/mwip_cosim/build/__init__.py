"""Building the MWIP FMUs: pythonfmu for the Python side, the project's runtime for the binary.

- :mod:`~mwip_cosim.build.fmus`: the FMUs of the project, the bundled copy of :mod:`mwip` under a
  content-hashed name, the model description's additions, validation, ``build_fmus.py``'s ``main``;
- :mod:`~mwip_cosim.build.documentation`: each FMU's ``documentation/index.html``, with the verdicts of
  the verification embedded only when computed from the FMU's own sources;
- :mod:`~mwip_cosim.build.native`: the C compiler, the runtime (``mwip_cosim/runtime``) and the plain
  C host (``mwip_cosim/c_host``);
- :mod:`~mwip_cosim.build.cross`: the runtime for win64 and darwin64, cross-compiled with zig.
"""

from mwip_cosim.build.documentation import DOCUMENTATION, embed_verdicts, git_provenance, write_documentation
from mwip_cosim.build.fmus import (
    DEFAULT_OUT,
    ENTRY_SCRIPT,
    FMUS,
    PYTHONFMU_API,
    RUNTIME_FILE,
    FmuSpec,
    build_fmus,
    build_python_fmu,
    bundled_package,
    default_problems,
    ensure_fmus,
    entry_script,
    fmu_tag,
    fmus_current,
    install_runtime,
    main,
    pythonfmu_build,
    source_dir,
    source_tag,
    unpack_fmu,
    validate,
    variable_rows,
    variables_markdown,
)
from mwip_cosim.build.native import (
    C_HOST_SOURCE,
    LIBRARY_EXTENSIONS,
    RUNTIME_CFLAGS,
    RUNTIME_DIR,
    RUNTIME_HEADERS,
    RUNTIME_SOURCES,
    BuildError,
    build_libpython,
    c_compiler,
    c_host_env,
    compile_c_host,
    compile_runtime,
    fmi_headers,
    run_compiler,
)

__all__ = [
    "C_HOST_SOURCE",
    "DEFAULT_OUT",
    "DOCUMENTATION",
    "ENTRY_SCRIPT",
    "FMUS",
    "LIBRARY_EXTENSIONS",
    "PYTHONFMU_API",
    "RUNTIME_CFLAGS",
    "RUNTIME_DIR",
    "RUNTIME_FILE",
    "RUNTIME_HEADERS",
    "RUNTIME_SOURCES",
    "BuildError",
    "FmuSpec",
    "build_fmus",
    "build_libpython",
    "build_python_fmu",
    "bundled_package",
    "c_compiler",
    "c_host_env",
    "compile_c_host",
    "compile_runtime",
    "default_problems",
    "embed_verdicts",
    "ensure_fmus",
    "entry_script",
    "fmi_headers",
    "fmu_tag",
    "fmus_current",
    "git_provenance",
    "install_runtime",
    "main",
    "pythonfmu_build",
    "run_compiler",
    "source_dir",
    "source_tag",
    "unpack_fmu",
    "validate",
    "variable_rows",
    "variables_markdown",
    "write_documentation",
]
