#!/usr/bin/env python3
"""Build every MWIP FMU and validate it: ``python build_fmus.py [--out DIR] [--verified]`` (default ``build/fmus``).

``--verified`` also verifies the FMUs built and embeds the verdicts in each FMU's
``documentation/index.html``: that is ``mwip-cosim build --verified``, run through the CLI (the one
place that may import the verification).

Runs from a clone without installing the project itself: the repository's own
sources are put first on ``sys.path``, so the FMUs always bundle this tree. Its
dependencies (pythonfmu, fmpy) and a C compiler must be there: ``pip install -e .``
installs them; without them it stops with one line saying what is missing.
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE / "fmu_src"), str(HERE / "src")]

from mwip_cosim.build import main  # noqa: E402

if __name__ == "__main__":
    if "--verified" in sys.argv[1:]:
        # One implementation of build-verify-embed: the CLI's `build` command.
        try:
            from mwip_cosim.cli import main as cli_main
        except ModuleNotFoundError as exc:
            sys.exit(
                f"error: {exc.name} is not installed in {sys.executable}; install the project first: pip install -e ."
            )
        sys.exit(cli_main(["build", *sys.argv[1:]]))
    sys.exit(main())
