"""Write the verification report: summary.json, report.md, report.html, junit.xml and the figures."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from mwip_cosim.files import atomic_savefig, atomic_write_text


def _json_default(x: object) -> object:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _clean(x: object) -> object:
    """Replace non-finite floats by strings, so that summary.json is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def as_json(summary: dict) -> dict:
    """The summary exactly as ``summary.json`` stores it: strict JSON types, non-finite floats as strings.

    Parameters
    ----------
    summary : dict
        Raw summary, as :func:`verification.verify` builds it (numpy values, non-finite floats).

    Returns
    -------
    dict
        The JSON round trip.
    """
    return json.loads(json.dumps(_clean(summary), default=_json_default))


def _compact(names: list[str]) -> str:
    """``plant.{mb, Ib}; controller.{gamma}``: parameters grouped by component, in their order."""
    groups: dict[str, list[str]] = {}
    for ref in names:
        component, _, name = ref.partition(".")
        groups.setdefault(component, []).append(name)
    return "; ".join(f"{c}.{{{', '.join(n)}}}" for c, n in groups.items()) or "none"


def dependency_rows(summary: dict) -> list[tuple[str, str, str]]:
    """Each claim, the FMU parameters its verdict is computed from, and whether the variant changed one.

    Parameters
    ----------
    summary : dict
        From :func:`verification.verify` (``dependencies`` and ``variant``).

    Returns
    -------
    list of tuple of str
        ``(claim, parameters, changed by the variant)``, the changed ones named.
    """
    changed = (summary.get("variant") or {}).get("set") or {}
    rows = []
    for claim, names in (summary.get("dependencies") or {}).items():
        moved = [n for n in names if n in changed]
        rows.append((claim, _compact(names), ", ".join(moved) if moved else "no"))
    return rows


def variant_text(summary: dict) -> str:
    """One sentence: the parameters the verification ran with.

    Parameters
    ----------
    summary : dict
        From :func:`verification.verify`.

    Returns
    -------
    str
        The sentence.
    """
    changed = (summary.get("variant") or {}).get("set") or {}
    if not changed:
        return "Parameters: the FMUs' start values (the paper's setting, Tables 2 and 3)."
    return (
        "Parameters: the FMUs' start values with "
        + ", ".join(f"{k} = {v!r}" for k, v in changed.items())
        + " (verify --set); the claims that do not depend on them keep the verdicts of the start values."
    )


def plot_figures(out: Path, figures: dict) -> list[str]:
    """S(t), the observer error, reaching times against their bound, and the LMI rate over the domain.

    Parameters
    ----------
    out : pathlib.Path
        Directory.
    figures : dict
        ``paper`` (a Run), ``cosim`` (``t``, ``tilde``, ``S``), ``cases`` (reaching runs), ``lmi_curve``; and
        ``box_claims`` (the FMU claims' dicts) with ``box_records`` (:func:`verification.fmu_box.run_box`).

    Returns
    -------
    list of str
        The PNG file names.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mwip.core import TSMC_NDO_GAINS

    g = figures.get("gains", TSMC_NDO_GAINS)
    names = []
    paper, cosim = figures["paper"], figures["cosim"]

    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    ax.plot(paper.t, paper.signals["S"], lw=1.0, label="continuous-time loop")
    ax.plot(cosim["t"], cosim["S"], "--", lw=0.8, label="co-simulation, h = 1 ms")
    for sign in (1, -1):
        ax.axhline(sign * g.phi, color="k", lw=0.6, ls=":")
    ax.set(xlabel="time [s]", ylabel="S [rad/s]", title="Sliding variable S(t), paper scenario (dotted: ±φ)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    atomic_savefig(fig, out / "S.png", dpi=110)
    names.append("S.png")

    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    ax.semilogy(cosim["t"], np.abs(cosim["tilde"][:, 0]) + 1e-12, lw=0.8, label=r"$|\tilde\tau_{d1}|$")
    ax.semilogy(cosim["t"], np.abs(cosim["tilde"][:, 1]) + 1e-12, lw=0.8, label=r"$|\tilde\tau_{d2}|$")
    ax.axhline(g.d1, color="k", ls=":", lw=0.8, label="d1 = d2 (Assumption 1)")
    ax.set(xlabel="time [s]", ylabel="N·m", title="Observer error along the co-simulated paper scenario")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    atomic_savefig(fig, out / "tau_tilde.png", dpi=110)
    names.append("tau_tilde.png")

    cases = figures["cases"]
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    x = np.arange(len(cases))
    ax.bar(x - 0.2, [c["t_reach"] or np.nan for c in cases], 0.4, label="measured")
    ax.bar(x + 0.2, [c["bound"] for c in cases], 0.4, label=r"bound $A_{max}(|S_0|-\phi)/\gamma$")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{i + 1}{'' if c['assumption1_held'] else '*'}" for i, c in enumerate(cases)])
    ax.set(ylabel="reaching time [s]", xlabel="case (* Assumption 1 violated along the run; see report)")
    ax.set_title("Reaching time: measured against the bound from (29)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both", axis="y")
    atomic_savefig(fig, out / "reaching_time.png", dpi=110)
    names.append("reaching_time.png")

    if figures.get("box_claims") and figures.get("box_records"):
        names.append(_plot_box(out, figures["box_claims"], figures["box_records"], plt))

    curve = np.array(figures["lmi_curve"])
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    ax.plot(curve[:, 0], curve[:, 1], "o-")
    ax.set(
        xlabel=r"domain half-width $\theta_{max}$ [rad]",
        ylabel=r"certified rate $\alpha$ [1/s]",
        title=f"LMI decay rate of the observer error, X = [[{g.c1:g}, {g.c2:g}], [{g.c3:g}, {g.c4:g}]]",
    )
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    atomic_savefig(fig, out / "lmi_rate.png", dpi=110)
    names.append("lmi_rate.png")
    return names


def _plot_box(out: Path, claims: list[dict], records: list[dict], plt) -> str:
    """``box.png``: each FMU claim's outcome per Sobol sample, and the measured-to-bound ratios behind them."""
    from matplotlib.colors import ListedColormap

    outcomes = ("holds", "fails", "not applicable")
    grid = np.array([[outcomes.index(o) for o in c["evidence"]["per_sample"]] for c in claims])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), constrained_layout=True, height_ratios=(1, 1.3))
    top.imshow(grid, aspect="auto", cmap=ListedColormap(["#1a7f37", "#cf222e", "#d0d7de"]), vmin=0, vmax=2)
    top.set_yticks(range(len(claims)), [c["id"] for c in claims], fontsize=8)
    top.set_xticks(range(grid.shape[1]), [str(r["sample"].get("sample", i)) for i, r in enumerate(records)], fontsize=7)
    top.set(
        xlabel="Sobol sample",
        title="Claims through the FMUs over the box: green holds, red fails, grey premise not met",
    )
    series = {
        "t_r / envelope of (29), run A": [r["A"].get("ratio_to_envelope") for r in records],
        "t_r / Theorem 2's bound, run A": [r["A"].get("ratio_to_global_bound") for r in records],
        "max |tau_tilde|_P / LMI bound, run A": [r["A"].get("max_ratio_to_decay_bound") for r in records],
        "|theta_w'| late / 5 % of at 5 s, run C": [
            # theta_w_decays: within 5 % of |theta_w'(5 s)|, with its floor of 1e-9 rad/s.
            r["C"]["internal"]["max_abs_omega_w_last_10s"] / max(0.05 * abs(r["C"]["internal"]["omega_w_at_5s"]), 1e-9)
            if "internal" in (r.get("C") or {})
            else None
            for r in records
        ],
    }
    x = np.arange(len(records))
    for i, (label, values) in enumerate(series.items()):
        y = np.array([np.nan if v is None else v for v in values], dtype=float)
        bottom.plot(x + 0.1 * (i - 1.5), y, "o", ms=4, label=label)
    bottom.set_xticks(x, [str(r["sample"].get("sample", i)) for i, r in enumerate(records)], fontsize=7)
    bottom.axhline(1.0, color="k", lw=0.8, ls=":")
    bottom.set_yscale("log")
    bottom.set(xlabel="Sobol sample", ylabel="measured / bound (<= 1: within)", title="What the verdicts rest on")
    bottom.legend(fontsize=7, ncols=2)
    bottom.grid(alpha=0.3, which="both", axis="y")
    atomic_savefig(fig, out / "box.png", dpi=110)
    return "box.png"


def markdown(summary: dict, figures: list[str]) -> str:
    """The report as Markdown.

    Parameters
    ----------
    summary : dict
        From :func:`verification.verify`.
    figures : list of str
        PNG names to show.

    Returns
    -------
    str
        The report.
    """
    lines = [
        "# Verification of Ri et al. (2014): the paper's claims, checked",
        "",
        f"Profile `{summary['profile']}`, seed {summary['seed']}. Box of the body parameters: "
        + ", ".join(f"{k} in [{v[0]:.4g}, {v[1]:.4g}]" for k, v in summary["box"].items())
        + ". "
        + variant_text(summary),
        "",
        "| claim | verdict | examples | equation | domain |",
        "|---|---|---|---|---|",
    ]
    for c in summary["claims"]:
        lines.append(f"| `{c['id']}` | **{c['verdict']}** | {c['examples']} | {c['equation']} | {c['domain']} |")
    lines.append("")
    rows = dependency_rows(summary)
    if rows:
        lines += [
            "## Which parameters each claim depends on",
            "",
            "The FMU parameters each check reads (`verify --set COMPONENT.NAME=VALUE` changes them).",
            "",
            "| claim | depends on | changed by this variant |",
            "|---|---|---|",
        ]
        lines += [f"| `{claim}` | {names} | {moved} |" for claim, names, moved in rows]
        lines.append("")
    if "mutations" in summary:
        from .mutants import markdown_table

        lines += markdown_table(summary["mutations"])
    for name in figures:
        lines += [f"![{name}]({name})", ""]
    for c in summary["claims"]:
        lines += [
            f"## `{c['id']}`: {c['verdict']}",
            "",
            f"*Claim ({c['equation']}):* {c['statement']}",
            "",
            f"*Domain:* {c['domain']}",
            "",
        ]
        if c["reason"]:
            lines += [f"*Why inconclusive:* {c['reason']}", ""]
        if c["premises"]:
            lines += ["*Premises:*", ""]
            lines += [
                f"- {'met' if p['met'] else '**not met**'}: {p['name']}" + (f" ({p['detail']})" if p["detail"] else "")
                for p in c["premises"]
            ]
            lines.append("")
        if c["reproduce"]:
            lines += [f"*Reproduce:* `{c['reproduce']}`", ""]
        lines += [
            "*Evidence:*",
            "",
            "```json",
            json.dumps(_clean(c["evidence"]), indent=1, default=_json_default)[:6000],
            "```",
            "",
        ]
        if c["counterexample"] is not None:
            lines += [
                "*Counterexample:*",
                "",
                "```json",
                json.dumps(_clean(c["counterexample"]), indent=1, default=_json_default),
                "```",
                "",
            ]
    lines += ["## Versions", "", "```json", json.dumps(summary["versions"], indent=1), "```", ""]
    return "\n".join(lines)


def _html_mutations(mutations: dict) -> str:
    """The mutation table of :func:`verification.mutants.mutation_run` as HTML (killed cells in bold).

    Parameters
    ----------
    mutations : dict
        ``summary["mutations"]``.

    Returns
    -------
    str
        A heading, the claims no mutant killed, and the table.
    """
    claims = list(mutations["baseline"])
    missed = mutations["claims_not_killed"]
    head = "".join(f"<th><code>{html.escape(c)}</code></th>" for c in claims)
    rows = "<tr><td>baseline</td><td>none</td>" + "".join(f"<td>{mutations['baseline'][c]}</td>" for c in claims)
    for m in mutations["mutants"]:
        cells = (
            ["<td><strong>crashed</strong></td>"] * len(claims)
            if m["crashed"]
            else [
                f"<td><strong>killed: {'check raised' if c in m['killed_by_crash'] else html.escape(m['verdicts'][c])}"
                "</strong></td>"
                if c in m["killed"]
                else f"<td>{html.escape(m['verdicts'][c])}</td>"
                for c in claims
            ]
        )
        rows += f"</tr><tr><td>{html.escape(m['id'])}</td><td>{html.escape(m['description'])}</td>" + "".join(cells)
    finding = (
        "<p><strong>Claims no mutant killed:</strong> " + ", ".join(f"<code>{html.escape(c)}</code>" for c in missed)
        if missed
        else "<p>Every claim is killed by at least one mutant."
    )
    weak = mutations.get("mutants_without_fails")
    if weak:
        finding += "</p><p><strong>Mutants no kill to <em>fails</em> catches:</strong> " + ", ".join(
            f"<code>{html.escape(m)}</code>" for m in weak
        )
    elif weak == []:
        finding += "</p><p>Every mutant is caught by at least one kill to <em>fails</em>."
    return (
        f"<h2>Mutation testing</h2><p>Profile <code>{html.escape(mutations['profile'])}</code>, seed "
        f"{mutations['seed']}, {mutations['wall_time_s']:g} s.</p>{finding}</p>"
        f"<table><tr><th>mutant</th><th>defect</th>{head}</tr>{rows}</tr></table>"
    )


def html_report(summary: dict, figures: list[str]) -> str:
    """The report as a self-standing HTML page (figures beside it).

    Parameters
    ----------
    summary, figures
        As in :func:`markdown`.

    Returns
    -------
    str
        The page.
    """
    color = {"holds": "#1a7f37", "fails": "#cf222e", "holds-on-domain": "#9a6700", "inconclusive": "#57606a"}
    rows = "".join(
        f"<tr><td><code>{html.escape(c['id'])}</code></td>"
        f"<td style='color:{color[c['verdict']]};font-weight:bold'>{c['verdict']}</td>"
        f"<td>{c['examples']}</td><td>{html.escape(c['equation'])}</td><td>{html.escape(c['domain'])}</td></tr>"
        for c in summary["claims"]
    )
    sections = "".join(
        f"<h2 id='{c['id']}'><code>{c['id']}</code>: {c['verdict']}</h2>"
        f"<p><em>Claim ({html.escape(c['equation'])}):</em> {html.escape(c['statement'])}</p>"
        f"<p><em>Domain:</em> {html.escape(c['domain'])}</p>"
        + (f"<p><em>Why inconclusive:</em> {html.escape(c['reason'])}</p>" if c["reason"] else "")
        + (
            "<ul>"
            + "".join(
                f"<li>{'met' if p['met'] else '<strong>not met</strong>'}: {html.escape(p['name'])}"
                + (f" ({html.escape(p['detail'])})" if p["detail"] else "")
                + "</li>"
                for p in c["premises"]
            )
            + "</ul>"
            if c["premises"]
            else ""
        )
        + (f"<p><em>Reproduce:</em> <code>{html.escape(c['reproduce'])}</code></p>" if c["reproduce"] else "")
        + f"<details><summary>evidence</summary><pre>"
        f"{html.escape(json.dumps(_clean(c['evidence']), indent=1, default=_json_default))}</pre></details>"
        + (
            f"<p><em>Counterexample:</em></p><pre>"
            f"{html.escape(json.dumps(_clean(c['counterexample']), indent=1, default=_json_default))}</pre>"
            if c["counterexample"] is not None
            else ""
        )
        for c in summary["claims"]
    )
    images = "".join(f"<p><img src='{name}' alt='{name}' style='max-width:100%'></p>" for name in figures)
    deps = dependency_rows(summary)
    if deps:
        images = (
            "<h2>Which parameters each claim depends on</h2><p>The FMU parameters each check reads "
            "(<code>verify --set COMPONENT.NAME=VALUE</code> changes them).</p><table><tr><th>claim</th>"
            "<th>depends on</th><th>changed by this variant</th></tr>"
            + "".join(
                f"<tr><td><code>{html.escape(c)}</code></td><td>{html.escape(n)}</td><td>{html.escape(m)}</td></tr>"
                for c, n, m in deps
            )
            + "</table>"
            + images
        )
    if "mutations" in summary:
        images = _html_mutations(summary["mutations"]) + images
    return (
        "<!doctype html><html><head><meta charset='utf-8'><title>Verification of Ri et al. (2014)</title>"
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}td,th{border:1px solid #ccc;"
        "padding:4px;vertical-align:top}table{border-collapse:collapse}pre{background:#f6f8fa;padding:6px;"
        "overflow:auto}</style></head><body>"
        f"<h1>Verification of Ri et al. (2014)</h1><p>Profile <code>{summary['profile']}</code>, seed "
        f"{summary['seed']}. {html.escape(variant_text(summary))}</p>"
        "<table><tr><th>claim</th><th>verdict</th><th>examples</th><th>equation</th><th>domain</th></tr>"
        f"{rows}</table>{images}{sections}</body></html>"
    )


def junit(summary: dict) -> str:
    """JUnit XML: one test case per claim; ``fails`` is a ``<failure>`` (a finding), ``inconclusive`` is ``<skipped>``.

    Parameters
    ----------
    summary : dict
        From :func:`verification.verify`.

    Returns
    -------
    str
        The XML.
    """
    claims = summary["claims"]
    failures = sum(c["verdict"] == "fails" for c in claims)
    skipped = sum(c["verdict"] == "inconclusive" for c in claims)
    suite = ET.Element(
        "testsuite",
        name="mwip-cosim.verification",
        tests=str(len(claims)),
        failures=str(failures),
        skipped=str(skipped),
        errors="0",
        time=f"{sum(summary['wall_time_s'].values()):.3f}",
    )
    for c in claims:
        case = ET.SubElement(
            suite, "testcase", classname="paper_claims", name=c["id"], time=f"{summary['wall_time_s'][c['id']]:.3f}"
        )
        ET.SubElement(case, "system-out").text = f"verdict: {c['verdict']}\ndomain: {c['domain']}"
        if c["verdict"] == "fails":
            failure = ET.SubElement(case, "failure", message=f"finding: {c['statement']}", type="ClaimFails")
            failure.text = json.dumps(_clean(c["counterexample"]), default=_json_default)
        elif c["verdict"] == "inconclusive":
            ET.SubElement(case, "skipped", message=f"inconclusive: {c['reason']}")
    return ET.tostring(suite, encoding="unicode", xml_declaration=True)


def write_reports(out: Path, summary: dict, figures: dict) -> None:
    """Write every report file into ``out``.

    Parameters
    ----------
    out : pathlib.Path
        Directory, created if needed.
    summary : dict
        From :func:`verification.verify`.
    figures : dict
        Data for :func:`plot_figures`; empty for none.
    """
    out.mkdir(parents=True, exist_ok=True)
    # No figures when a check raised (verify(keep_going=True)): their data is incomplete.
    names = plot_figures(out, figures) if figures else []
    atomic_write_text(out / "summary.json", json.dumps(_clean(summary), indent=2, default=_json_default) + "\n")
    atomic_write_text(out / "report.md", markdown(summary, names))
    atomic_write_text(out / "report.html", html_report(summary, names))
    atomic_write_text(out / "junit.xml", junit(summary))
