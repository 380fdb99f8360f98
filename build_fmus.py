#!/usr/bin/env python3
"""Build every MWIP FMU and validate it: ``python build_fmus.py [--out DIR]`` (default ``build/fmus``).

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
    sys.exit(main())
