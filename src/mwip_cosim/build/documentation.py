"""Each FMU's own page, ``documentation/index.html``: what it implements, its variables, its verdicts.

FMI 2.0 keeps an FMU's documentation at ``documentation/index.html`` in the zip, so the page travels
with the FMU and reads without the project: what the FMU implements (its class docstring and model
description, with the equation numbers and their anchors in ``docs/equations.md`` named as text), its
variables (the rows of :func:`~mwip_cosim.build.fmus.variable_rows`, the same rows as the docs'
tables), and the machine verdicts of ``mwip-cosim verify`` on the claims it carries.

The rule that keeps verdicts from going stale: a verification summary is embedded only when its
``source_tag`` equals the FMU's own (:func:`~mwip_cosim.build.fmus.fmu_tag`), the hash of the sources
both were made from, and its ``verifier_tag`` equals the one the caller expects (the hash of the
verification code at hand, :func:`verification.runner.verifier_tag`, which this module may not import:
the CLI passes it). Any other summary is refused and the page says "not verified", as it does after a
plain build; ``mwip-cosim build --verified`` builds, verifies those FMUs and embeds the result.

Which verdicts go on which page: the TSMC-NDO controller's page carries every claim of the summary
(they are all about the TSMC-NDO loop); the plant's page carries the claims about the model
(``A_positive``, ``Q_positive``, ``internal_dynamics``, ``internal_dynamics_fmu``) and points to the TSMC-NDO page for the rest;
the TSMC and LQR baselines have no machine verdicts, and their pages say so.
"""

from __future__ import annotations

import ast
import html
import json
import shutil
import subprocess
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from mwip_cosim.build.accelerate import bundled_accelerator
from mwip_cosim.build.fmus import FMUS, fmu_tag, source_dir, variable_rows
from mwip_cosim.files import atomic_write

#: Where FMI 2.0 puts an FMU's documentation (its entry point), at the zip's root.
DOCUMENTATION = "documentation/index.html"

#: What a page without (current) verdicts says, verbatim.
NOT_VERIFIED = "not verified"

#: What the baselines' pages say: nothing in the verification is about them.
NO_VERDICTS = "no machine verdicts on this baseline"

#: The page of the plant names this page for the claims it does not carry.
VERDICTS_PAGE = "TsmcNdoController.fmu"


@dataclass(frozen=True)
class PageSpec:
    """What one FMU's page states beyond its model description and its sources.

    Attributes
    ----------
    equations : tuple of tuple of str
        ``(what, anchor)``: the equations the FMU implements, each with its anchor in
        ``docs/equations.md`` (written as text: the FMU is standalone).
    claims : tuple of str or None
        The ids of the claims whose verdicts the page carries; None for every claim of the summary,
        ``()`` for none (a baseline).
    claims_note : str
        Why these claims are on this page.
    """

    equations: tuple[tuple[str, str], ...]
    claims: tuple[str, ...] | None
    claims_note: str


#: The page of each FMU of :data:`~mwip_cosim.build.fmus.FMUS`.
PAGES: dict[str, PageSpec] = {
    "MwipPlant": PageSpec(
        equations=(
            ("(4) the matrix form M(q) q'' + N(q, q') + F(q') = tau + tau_ext", "eq-4"),
            ("(3) the model with the external disturbance tau_ex where u acts", "eq-3"),
            ("(5) the terms M, N, F of (4)", "eq-5"),
            ("(31) the external disturbance tau_ex = A sin(w t + p)", "eq-31"),
            ("Table 2: the true parameters", "table-2"),
        ),
        claims=("A_positive", "Q_positive", "internal_dynamics", "internal_dynamics_fmu"),
        claims_note=(
            "The claims about the model: A = det M(q) > 0 and Q = m11 + m12 cos theta_b > 0 are properties of "
            "its mass matrix, internal_dynamics (Theorem 3) is the bounded wheel dynamics of the second row "
            "of (3) under the TSMC-NDO loop, and internal_dynamics_fmu the same through these FMUs over the box. Every claim, these included, is on the page of "
            f"{VERDICTS_PAGE}, with the same provenance."
        ),
    ),
    "TsmcNdoController": PageSpec(
        equations=(
            ("(13)-(18) the nonlinear disturbance observer, without acceleration", "eq-13"),
            ("(23) the sliding surface S = omega_b + c theta_b - v' - c v", "eq-23"),
            ("(32)-(33) the augmenting cubic v(t) and its coefficients", "eq-32"),
            ("(25)-(26) the control law and its switching gain k", "eq-25"),
            ("(34) sat(S/phi) in place of sgn(S)", "eq-34"),
            ("Table 2 (nominal) and Table 3: the parameters", "table-3"),
        ),
        claims=None,
        claims_note="Every claim of the verification is about the TSMC-NDO loop: all of them are on this page.",
    ),
    "TsmcController": PageSpec(
        equations=(
            ("the TSMC of ref. [14] (Park and Tsuji 1999), reconstructed: the paper gives no law", "tsmc-baseline"),
            ("(23) the sliding surface", "eq-23"),
            ("(32)-(33) the augmenting cubic", "eq-32"),
            ("(34) sat(S/phi)", "eq-34"),
        ),
        claims=(),
        claims_note=f"{NO_VERDICTS}: the verification checks the claims of the TSMC-NDO loop only.",
    ),
    "LqrController": PageSpec(
        equations=(("u = -K x, x = [omega_w, theta_b, omega_b], the paper's K (Section 4)", "lqr-baseline"),),
        claims=(),
        claims_note=f"{NO_VERDICTS}: the verification checks the claims of the TSMC-NDO loop only.",
    ),
}


def git_provenance(root: str | Path | None = None) -> dict[str, str | None]:
    """The git commit of the checkout the FMUs are built from, when it is clean.

    Parameters
    ----------
    root : str or pathlib.Path, optional
        A directory inside the checkout; by default the one of the bundled :mod:`mwip` sources.

    Returns
    -------
    dict
        ``commit``: ``git rev-parse HEAD`` when ``git status --porcelain`` is empty, else None;
        ``note``: the state in words ("clean checkout", "uncommitted changes", "git not found", ...).
    """
    root = Path(root) if root is not None else source_dir()
    git = shutil.which("git")
    if git is None:
        return {"commit": None, "note": "git not found: no commit recorded"}

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([git, *args], cwd=root, capture_output=True, text=True, timeout=30)

    try:
        head = run("rev-parse", "HEAD")
        if head.returncode != 0:
            return {"commit": None, "note": "not a git checkout: no commit recorded"}
        status = run("status", "--porcelain")
    except (OSError, subprocess.SubprocessError) as exc:
        return {"commit": None, "note": f"git failed ({exc}): no commit recorded"}
    if status.returncode != 0 or status.stdout.strip():
        # A commit names the sources only when nothing differs from it.
        return {"commit": None, "note": "the working tree has uncommitted changes: no commit recorded"}
    return {"commit": head.stdout.strip(), "note": "clean checkout"}


def _class_docstring(zf: zipfile.ZipFile, model: str) -> str:
    """The adapter class's docstring, read from the FMU's own copy of its source (not imported).

    Parsing, not importing: the build must not import the FMU adapters, and the bundled copy is the code
    the FMU runs. The numpydoc ``Parameters`` section (the runtime's keyword arguments) is left out.
    """
    spec = next(s for s in FMUS if s.model == model)
    module_path = spec.module.replace(".", "/") + ".py"
    names = [n for n in zf.namelist() if n.startswith("resources/mwip_") and n.endswith("/" + module_path)]
    if not names:
        return ""
    tree = ast.parse(zf.read(names[0]).decode())
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name == model:
            text = ast.get_docstring(node) or ""
            return text.split("\nParameters\n----------")[0].strip()
    return ""


def _claims_for(spec: PageSpec, summary: dict) -> list[dict]:
    claims = summary.get("claims", [])
    if spec.claims is None:
        return list(claims)
    return [c for c in claims if c.get("id") in spec.claims]


def _table(header: Iterable[str], rows: Iterable[Iterable[object]]) -> str:
    e = html.escape
    out = ["<table>", "<tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>" for row in rows]
    out.append("</table>")
    return "\n".join(out)


def _verification_section(
    spec: PageSpec, tag: str | None, summary: dict | None, verifier: str | None
) -> tuple[str, bool]:
    """The page's verification section, and whether verdicts were embedded."""
    e = html.escape
    if spec.claims == ():
        return f"<p><strong>{e(NOT_VERIFIED)}</strong>: {e(spec.claims_note)}</p>", False
    if summary is None:
        return (
            f"<p><strong>{e(NOT_VERIFIED)}</strong>: no verification summary was embedded in this FMU "
            "(<code>mwip-cosim build --verified</code> builds, verifies and embeds).</p>",
            False,
        )
    theirs = summary.get("source_tag")
    if tag is None or theirs != tag:
        # The rule: verdicts computed from other sources say nothing about this FMU.
        return (
            f"<p><strong>{e(NOT_VERIFIED)}</strong>: the verification summary offered was computed from "
            f"sources {e(str(theirs))}, this FMU was built from sources {e(str(tag))}; "
            "it was refused (stale verdicts are never embedded).</p>",
            False,
        )
    if verifier is None or summary.get("verifier_tag") != verifier:
        # The same sources judged by another version of the checks: those verdicts may be ones a fixed check
        # would no longer give.
        return (
            f"<p><strong>{e(NOT_VERIFIED)}</strong>: the verification summary offered was computed by "
            f"verification code {e(str(summary.get('verifier_tag')))}, the verification at hand is "
            f"{e(str(verifier))}; it was refused (stale verdicts are never embedded).</p>",
            False,
        )
    changed = (summary.get("variant") or {}).get("set") or {}
    if changed:
        # Verdicts for other parameter values say nothing about the start values this FMU carries.
        return (
            f"<p><strong>{e(NOT_VERIFIED)}</strong>: the verification summary offered was computed for "
            f"parameters other than this FMU's start values ({e(', '.join(f'{k}={v!r}' for k, v in changed.items()))}"
            "); it was refused.</p>",
            False,
        )
    claims = _claims_for(spec, summary)
    parts = [
        f"<p><strong>verified</strong>: machine verdicts of <code>mwip-cosim verify</code>, computed from the "
        f"sources of this FMU (source tag <code>{e(tag)}</code>).</p>",
        f"<p>{e(spec.claims_note)}</p>",
        _table(
            ("setting", "value"),
            [
                ("profile", summary.get("profile", "")),
                ("seed", summary.get("seed", "")),
                ("source tag", summary.get("source_tag", "")),
                ("verifier tag", summary.get("verifier_tag", "")),
                ("body-parameter box", json.dumps(summary.get("box", {}), sort_keys=True)),
                ("reproduce", claims[0].get("reproduce", "") if claims else ""),
            ],
        ),
        _table(
            ("claim", "verdict", "equation", "certified domain", "examples", "statement", "reason"),
            [
                (
                    c.get("id", ""),
                    c.get("verdict", ""),
                    c.get("equation", ""),
                    c.get("domain", ""),
                    c.get("examples", ""),
                    c.get("statement", ""),
                    c.get("reason", ""),
                )
                for c in claims
            ],
        ),
    ]
    # What each verdict rests on: a verdict reads as a finding only with its premises met.
    premises = [
        (c.get("id", ""), p.get("name", ""), "yes" if p.get("met") else "no", p.get("detail", ""))
        for c in claims
        for p in c.get("premises", [])
    ]
    if premises:
        parts += ["<h3>Premises</h3>", _table(("claim", "premise", "met", "detail"), premises)]
    versions = summary.get("versions", {})
    if versions:
        parts.append("<h3>Versions</h3>")
        parts.append(_table(("package", "version"), sorted(versions.items())))
    return "\n".join(parts), True


def render_page(
    fmu: str | Path, summary: dict | None = None, git: dict | None = None, verifier_tag: str | None = None
) -> tuple[str, bool]:
    """The HTML of an FMU's ``documentation/index.html``.

    Parameters
    ----------
    fmu : str or pathlib.Path
        A project FMU (one of :data:`~mwip_cosim.build.fmus.FMUS`).
    summary : dict, optional
        A verification summary (``summary.json``); embedded only if its ``source_tag`` is the FMU's and
        its ``verifier_tag`` is ``verifier_tag``.
    git : dict, optional
        :func:`git_provenance` of the build; computed here if not given.
    verifier_tag : str, optional
        The tag of the verification code at hand (:func:`verification.runner.verifier_tag`); without it
        no summary is embedded.

    Returns
    -------
    tuple of (str, bool)
        The page, and whether it carries verdicts.

    Raises
    ------
    ValueError
        If the FMU is not one of the project's.
    """
    from fmpy import read_model_description

    fmu = Path(fmu)
    md = read_model_description(str(fmu))
    model = md.coSimulation.modelIdentifier
    if model not in PAGES:
        raise ValueError(f"{fmu}: {model} is not one of the project's FMUs ({', '.join(PAGES)})")
    spec = PAGES[model]
    tag = fmu_tag(fmu)
    git = git if git is not None else git_provenance()
    with zipfile.ZipFile(fmu) as zf:
        docstring = _class_docstring(zf, model)
        core = bundled_accelerator(zf.namelist())
    verification, verified = _verification_section(spec, tag, summary, verifier_tag)
    e = html.escape
    page = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{e(model)}.fmu</title>",
        "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
        "table{border-collapse:collapse}td,th{border:1px solid #999;padding:.2em .5em;text-align:left;"
        "vertical-align:top}pre{white-space:pre-wrap}</style>",
        "</head>",
        "<body>",
        f"<h1>{e(model)}.fmu</h1>",
        f"<p>{e(md.description or '')}</p>",
        f"<p>Status: <strong>{'verified' if verified else e(NOT_VERIFIED)}</strong></p>",
        "<h2>What it implements</h2>",
        f"<pre>{e(docstring)}</pre>",
        "<p>Equations of Ri et al., Math. Probl. Eng. 2014, 284216, as the project reads them "
        "(anchors in the project's <code>docs/equations.md</code>):</p>",
        "<ul>",
        *(f"<li>{e(what)}: <code>docs/equations.md#{e(anchor)}</code></li>" for what, anchor in spec.equations),
        "</ul>",
        "<h2>Build</h2>",
        _table(
            ("property", "value"),
            [
                ("FMI version", md.fmiVersion),
                ("GUID", md.guid),
                ("generation tool", md.generationTool or ""),
                ("source tag (hash of the model sources)", tag or "unknown"),
                ("core", core),
                ("git commit", git.get("commit") or f"none ({git.get('note', '')})"),
            ],
        ),
        "<h2>Variables</h2>",
        _table(("name", "causality", "variability", "start", "unit", "description"), variable_rows(fmu)),
        "<h2>Verification</h2>",
        verification,
        "</body>",
        "</html>",
        "",
    ]
    return "\n".join(page), verified


def write_documentation(
    fmu: str | Path, summary: dict | None = None, git: dict | None = None, verifier_tag: str | None = None
) -> bool:
    """Write (or replace) an FMU's ``documentation/index.html``; every other member stays byte-identical.

    Parameters
    ----------
    fmu : str or pathlib.Path
        A project FMU, rewritten atomically in place.
    summary : dict, optional
        A verification summary; embedded only if its ``source_tag`` equals the FMU's
        (:func:`~mwip_cosim.build.fmus.fmu_tag`) and its ``verifier_tag`` is ``verifier_tag``, otherwise
        the page says "not verified".
    git : dict, optional
        :func:`git_provenance` of the build; computed here if not given.
    verifier_tag : str, optional
        As in :func:`render_page`.

    Returns
    -------
    bool
        Whether the page carries verdicts.
    """
    fmu = Path(fmu)
    page, verified = render_page(fmu, summary, git, verifier_tag)
    with zipfile.ZipFile(fmu) as src:

        def write(f) -> None:
            with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as dst:
                for item in src.infolist():
                    if item.filename != DOCUMENTATION:
                        # The original ZipInfo and bytes: the member, its compression and its time unchanged.
                        dst.writestr(item, src.read(item))
                # Dated like the model description, so a rebuild from the same sources differs only by the page.
                info = zipfile.ZipInfo(DOCUMENTATION, date_time=src.getinfo("modelDescription.xml").date_time)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                dst.writestr(info, page.encode())

        atomic_write(fmu, write, binary=True)
    return verified


def embed_verdicts(
    fmus_dir: str | Path,
    summary: dict | None,
    git: dict | None = None,
    quiet: bool = True,
    verifier_tag: str | None = None,
) -> dict[str, bool]:
    """Write every project FMU's page in ``fmus_dir``, with the summary's verdicts where they belong.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the FMUs (those of :data:`~mwip_cosim.build.fmus.FMUS` that are there).
    summary : dict or None
        A verification summary (``summary.json``); refused by each FMU whose tag is not its
        ``source_tag``; None: every page says "not verified".
    git : dict, optional
        :func:`git_provenance` of the build; computed once here if not given.
    quiet : bool, optional
        Do not print one line per FMU.
    verifier_tag : str, optional
        As in :func:`render_page`: the summary's must equal it.

    Returns
    -------
    dict of str to bool
        Model identifier to whether its page carries verdicts.
    """
    git = git if git is not None else git_provenance()
    done = {}
    for spec in FMUS:
        path = Path(fmus_dir) / f"{spec.model}.fmu"
        if not path.is_file():
            continue
        done[spec.model] = write_documentation(path, summary, git, verifier_tag)
        if not quiet:
            state = "verified" if done[spec.model] else NOT_VERIFIED
            print(f"{path}: {DOCUMENTATION} ({state})")
    return done
