"""mkdocs hook: keep matrix indices such as ``X[0][0]`` in table rows literal.

The variable tables on fmus.md are the FMUs' own text (``mwip_cosim.build.variables_markdown``), and some
descriptions index the observer gain as ``X[0][0]``. Python-Markdown leaves an undefined reference link as
text, but mkdocs-autorefs (needed by mkdocstrings for the API pages) reads ``[0][0]`` as a cross-reference
to a target ``0`` and warns, which ``--strict`` makes an error. Escaping the second bracket in the Markdown
handed to the renderer keeps the source identical to the FMUs' text and the rendered text the same.
"""

from __future__ import annotations

import re

_INDEX = re.compile(r"\[(\d+)\]\[(\d+)\]")


def on_page_markdown(markdown: str, **kwargs) -> str:
    """Escape ``[i][j]`` (digits only) in table rows."""
    return "\n".join(
        _INDEX.sub(r"[\1]\\[\2]", line) if line.lstrip().startswith("|") else line for line in markdown.split("\n")
    )
