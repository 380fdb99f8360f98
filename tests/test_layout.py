"""The layout shows the architecture: each folder one concern, the imports pointing down to the math.

The allowed imports per part are the architecture page of the docs (``docs/architecture.md``) as a
test: an import that is not allowed here is a dependency that runs the wrong way. Imports under
``if TYPE_CHECKING:`` are not dependencies at run time and are left out.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {
    "mwip": ROOT / "fmu_src" / "mwip",
    "mwip_cosim": ROOT / "src" / "mwip_cosim",
    "verification": ROOT / "verification",
}

#: Each part of the project and the parts it may import (besides itself, the standard library and
#: third-party packages). Listed from the bottom up: a part imports only parts above it in this list.
ALLOWED: dict[str, set[str]] = {
    "mwip.core": set(),
    "mwip.fmi": {"mwip.core"},
    "mwip_cosim.files": set(),
    "mwip_cosim.csvstream": set(),
    "mwip_cosim.master": {"mwip_cosim.files", "mwip_cosim.csvstream"},
    "mwip_cosim.extras": {"mwip_cosim.master"},
    "mwip_cosim.scenario": {"mwip.core", "mwip_cosim.master"},
    "mwip_cosim.build": {"mwip", "mwip.core", "mwip_cosim.files", "mwip_cosim.scenario"},
    "mwip_cosim.reference": {"mwip.core", "mwip_cosim.scenario"},
    "mwip_cosim.interop": {
        "mwip.core",
        "mwip_cosim.build",
        "mwip_cosim.extras",
        "mwip_cosim.master",
        "mwip_cosim.reference",
        "mwip_cosim.files",
        "mwip_cosim.scenario",
    },
    "mwip_cosim.studies": {
        "mwip.core",
        "mwip_cosim.build",
        "mwip_cosim.extras",
        "mwip_cosim.interop",
        "mwip_cosim.master",
        "mwip_cosim.reference",
        "mwip_cosim.files",
        "mwip_cosim.scenario",
    },
    # mwip.fmi: the FMUs' parameter declarations, the names and start values verify --set may change.
    "verification": {
        "mwip.core",
        "mwip.fmi",
        "mwip_cosim.build",
        "mwip_cosim.extras",
        "mwip_cosim.master",
        "mwip_cosim.reference",
        "mwip_cosim.files",
        "mwip_cosim.scenario",
    },
    # Renders what the studies and the cross-check return (and runs them for the CLI: compute, then write).
    "mwip_cosim.reporting": {
        "mwip.core",
        "mwip_cosim.build",
        "mwip_cosim.interop",
        "mwip_cosim.master",
        "mwip_cosim.files",
        "mwip_cosim.scenario",
        "mwip_cosim.studies",
    },
    # The CLI is the one place that sees everything, the verification included.
    "mwip_cosim.cli": {"*"},
    # The packages' roots hold only their metadata (``__version__``): anyone may read them.
    "mwip": set(),
    "mwip_cosim": set(),
}
ROOTS = {"mwip", "mwip_cosim"}


def _part(module: str) -> str:
    """The most specific entry of :data:`ALLOWED` that ``module`` belongs to."""
    best = max((p for p in ALLOWED if module == p or module.startswith(p + ".")), key=len, default=None)
    assert best is not None, f"{module} is in no part of the layout; add it to ALLOWED and docs/architecture.md"
    return best


def _modules() -> dict[str, Path]:
    out = {}
    for top, root in SOURCES.items():
        for path in root.rglob("*.py"):
            parts = [top, *path.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _type_checking_only(tree: ast.Module) -> set[int]:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return skip


def _imports(module: str, path: Path) -> set[str]:
    """Every project module ``module`` imports, at module level or inside functions."""
    tree = ast.parse(path.read_text())
    skip = _type_checking_only(tree)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found |= {f"{base}.{alias.name}" for alias in node.names}
    modules = _modules()
    return {name for name in found if name in modules}


MODULES = _modules()


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module):
    part = _part(module)
    allowed = ALLOWED[part]
    if "*" in allowed:
        return
    wrong = sorted(
        name
        for name in _imports(module, MODULES[module])
        if name not in ROOTS and _part(name) != part and _part(name) not in allowed
    )
    assert not wrong, f"{module} ({part}) imports {wrong}; {part} may import {sorted(allowed) or 'nothing of ours'}"


def test_nothing_but_the_cli_imports_the_verification():
    users = sorted(
        m
        for m in MODULES
        if not m.startswith("verification") and any(n.startswith("verification") for n in _imports(m, MODULES[m]))
    )
    assert users == ["mwip_cosim.cli"]


def test_the_check_sees_a_wrong_import(tmp_path):
    """A planted upward import (the master importing the scenario) is caught."""
    planted = tmp_path / "planted.py"
    planted.write_text("from mwip_cosim.scenario import CLOSED_LOOP\n")
    assert "mwip_cosim.scenario" in _imports("mwip_cosim.master.planted", planted)
    assert _part("mwip_cosim.scenario") not in ALLOWED[_part("mwip_cosim.master.planted")]
