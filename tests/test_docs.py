"""The docs hold together: equation anchors, relative links, the FMUs' own variable tables, the README's commands.

Citation forms parsed in ``fmu_src/``, ``src/`` and ``verification/``: ``eq. (N)``, ``eqs. (N), (M)``,
``eqs. (N)-(M)`` (hyphen or en dash), ``eq. N``, ``eqs. N-M``, and a bare ``(N)`` or ``(N)-(M)`` after a word
("the law (25)", "cubic (32)-(33)"). A range cites every equation in it: ``(13)-(34)`` cites 13, 14, ..., 34,
each of which must have its anchor (``eq-N``) in ``docs/equations.md``.

Anchors are the ids Python-Markdown gives (what mkdocs links to): explicit ``{#id}`` of attr_list, ``id="..."``
of raw HTML, and heading slugs by the rules of ``markdown.extensions.toc.slugify``, reimplemented here so that
the test needs no docs extra; where Python-Markdown is installed, a test checks the two agree.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest
from tools import require_module

from mwip_cosim.build import variables_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = ROOT / "docs"
EQUATIONS = DOCS / "equations.md"
CODE_DIRS = ("fmu_src", "src", "verification")
MODELS = ["MwipPlant", "TsmcNdoController", "TsmcController", "LqrController"]

_DASH = r"\s*[-\u2013]\s*"
# "eq. (4)", "eqs. (4), (13)-(18) and (25)", "eq. 4", "eqs. 3-5"; not "succeq 0" (no word start) nor "eq30_x".
_ITEM = rf"\(?\d+\)?(?:{_DASH}\(?\d+\)?)?"
_EQ_LIST = re.compile(rf"\beqs?(?:\.\s*|\s+)({_ITEM}(?:(?:\s*,\s*|\s+and\s+){_ITEM})*)", re.IGNORECASE)
# A bare "(25)" or "(32)-(33)" after a word and a space, a comma, or a double quote: "law (25)", ", (23)", '"(17)'.
# Never "(0)": that is an initial value ("theta_b (0)"), not an equation.
_BARE = re.compile(rf"(?:(?<=[A-Za-z,;] )|(?<=\"))\(([1-9]\d?)\)(?:{_DASH}\(([1-9]\d?)\))?")
_C_KEYWORDS = ("while", "if", "for", "switch", "sizeof", "return")


def citations(text: str) -> set[int]:
    """Equation numbers cited in ``text``; a range cites every number in it."""
    cited: set[int] = set()

    def add(a: str, b: str | None) -> None:
        lo, hi = int(a), int(b) if b else int(a)
        cited.update(range(min(lo, hi), max(lo, hi) + 1))

    for m in _EQ_LIST.finditer(text):
        for item in re.finditer(rf"\(?(\d+)\)?(?:{_DASH}\(?(\d+)\)?)?", m.group(1)):
            add(item.group(1), item.group(2))
    for m in _BARE.finditer(text):
        before = text[max(0, m.start() - 10) : m.start()].split()
        if before and before[-1] in _C_KEYWORDS:
            continue  # C: "while (0)"
        add(m.group(1), m.group(2))
    return cited


def cited_in_code() -> dict[int, list[str]]:
    """Every equation number cited in the code, with where."""
    where: dict[int, list[str]] = {}
    for d in CODE_DIRS:
        for path in sorted((ROOT / d).rglob("*")):
            if path.suffix not in (".py", ".c", ".h") or "__pycache__" in path.parts:
                continue
            for lineno, line in enumerate(path.read_text().splitlines(), 1):
                for n in citations(line):
                    where.setdefault(n, []).append(f"{path.relative_to(ROOT)}:{lineno}")
    return where


def slugify(value: str, separator: str = "-") -> str:
    """``markdown.extensions.toc.slugify``: ASCII-folded, word characters, lower case, runs to one separator."""
    value = unicodedata.normalize("NFKD", value).encode("ascii", "ignore").decode("ascii")
    value = re.sub(r"[^\w\s-]", "", value).strip().lower()
    return re.sub(rf"[{separator}\s]+", separator, value)


def _strip_code(text: str) -> str:
    """The text without fenced or indented code blocks (their lines blanked, so line numbers stay)."""
    out, fence = [], None
    for line in text.splitlines():
        stripped = line.lstrip()
        if fence is None and (stripped.startswith("```") or stripped.startswith("~~~")):
            fence = stripped[:3]
            out.append("")
        elif fence is not None:
            if stripped.startswith(fence):
                fence = None
            out.append("")
        else:
            out.append(line)
    return "\n".join(out)


def anchors(path: Path) -> set[str]:
    """The ids a page offers: explicit ``{#id}``, HTML ``id="..."``, heading slugs (de-duplicated as toc does)."""
    text = _strip_code(path.read_text())
    ids = set(re.findall(r"""\bid=["']([^"']+)["']""", text))
    for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*\s*$", text, flags=re.M):
        heading = m.group(1)
        explicit = re.search(r"\{\s*#([\w-]+)[^}]*\}\s*$", heading)
        if explicit:
            ids.add(explicit.group(1))
            continue
        heading = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).replace("`", "").replace("**", "")
        slug, n = slugify(heading), 0
        while (slug if n == 0 else f"{slug}_{n}") in ids:
            n += 1
        ids.add(slug if n == 0 else f"{slug}_{n}")
    return ids


def relative_links(path: Path) -> list[tuple[int, str]]:
    """``(line, target)`` of every Markdown link that is not absolute, outside code."""
    links = []
    for lineno, line in enumerate(_strip_code(path.read_text()).splitlines(), 1):
        line = re.sub(r"`[^`]*`", "", line)
        for target in re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", line):
            if not re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                links.append((lineno, target))
    return links


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def test_citation_forms_are_parsed():
    assert citations("the plant, eq. (4), with the disturbance (31)") == {4, 31}
    assert citations("the TSMC-NDO, eqs. (13)\u2013(34)") == set(range(13, 35))
    assert citations("eqs. (15), (23)-(26), (34) and (8)") == {8, 15, 23, 24, 25, 26, 34}
    assert citations("Eq. 4; eqs. 3-5 and eq 7") == {3, 4, 5, 7}
    assert citations('equation="(17); D2 in (18), (25)"') == {17, 18, 25}
    assert citations(r"\succeq 0, eq30_residual, Ri et al. (2014), f(3), v'(0), theta_b (0), while (1)") == set()


def test_every_equation_cited_in_the_code_has_its_anchor():
    cited = cited_in_code()
    assert len(cited) >= 25, sorted(cited)  # the parser finds the code's citations at all
    offered = anchors(EQUATIONS)
    missing = {n: where[:3] for n, where in sorted(cited.items()) if f"eq-{n}" not in offered}
    assert not missing, f"equations cited in the code without an anchor eq-N in docs/equations.md: {missing}"


def test_the_code_cites_docs_equations_not_a_file_outside_the_repo():
    stale = [
        f"{p.relative_to(ROOT)}:{i}"
        for d in CODE_DIRS
        for p in sorted((ROOT / d).rglob("*.py"))
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if "EQUATIONS.md" in line
    ]
    assert not stale, stale


@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    broken = []
    for lineno, target in relative_links(page):
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            broken.append(f"{lineno}: {target}: no such file")
        elif anchor and (dest.suffix != ".md" or anchor not in anchors(dest)):
            broken.append(f"{lineno}: {target}: no anchor #{anchor}")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


def test_anchor_rules_agree_with_python_markdown():
    markdown = require_module("markdown", why="the [test] extra: Python-Markdown renders the anchors")
    for page in sorted(DOCS.rglob("*.md")):
        html = markdown.markdown(page.read_text(), extensions=["toc", "attr_list", "tables", "fenced_code"])
        rendered = set(re.findall(r'<h[1-6][^>]*\bid="([^"]+)"', html)) | set(re.findall(r'<a id="([^"]+)"', html))
        assert rendered == anchors(page), (page.name, rendered ^ anchors(page))


@pytest.mark.integration
@pytest.mark.parametrize("model", MODELS)
def test_variable_table_matches_the_fmu(fmus, model):
    assert variables_markdown(fmus / f"{model}.fmu") in (DOCS / "fmus.md").read_text(), (
        f"docs/fmus.md's table of {model}.fmu is stale; regenerate it with mwip_cosim.build.variables_markdown"
    )


def test_readme_opens_with_the_two_commands_and_ci_runs_the_second():
    blocks = [b.split("```", 1)[0].strip() for b in README.split("```sh\n")[1:3]]
    assert blocks == ["pip install . && mwip-cosim paper", 'pip install -e ".[test]" && pytest']
    assert 'pip install -e ".[test]" && pytest' in (ROOT / ".ci" / "run").read_text()
