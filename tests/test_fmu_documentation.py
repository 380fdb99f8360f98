"""Each FMU carries ``documentation/index.html``; verdicts are embedded only from its own sources."""

from __future__ import annotations

import html
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from mwip_cosim.build import DOCUMENTATION, FMUS, fmu_tag, variable_rows
from mwip_cosim.build.documentation import NO_VERDICTS, NOT_VERIFIED, PAGES, embed_verdicts, write_documentation

pytestmark = pytest.mark.integration

CLAIMS = ("A_positive", "Q_positive", "lyapunov_decrease", "observer_lmi", "internal_dynamics", "a_later_claim")


def synthetic_summary(tag: str) -> dict:
    """A small summary in the shape of ``summary.json``, with a `<` to check the escaping."""
    claims = [
        {
            "id": cid,
            "statement": f"statement of {cid} <with markup>",
            "equation": "(29)",
            "verdict": "holds" if i % 2 == 0 else "holds-on-domain",
            "domain": f"domain of {cid}: mb in [150, 400]",
            "examples": 10 + i,
            "evidence": {},
            "counterexample": None,
            "premises": [{"name": f"premise of {cid}", "met": True, "detail": "ok"}],
            "reason": "",
            "reproduce": "mwip-cosim verify --profile ci --seed 7",
        }
        for i, cid in enumerate(CLAIMS)
    ]
    box = {"mb": [150.0, 400.0]}
    return {"claims": claims, "profile": "ci", "seed": 7, "box": box, "source_tag": tag, "verifier_tag": VERIFIER}


#: The verifier tag of the synthetic summaries, passed as the verification "at hand".
VERIFIER = "abcdefabcdef"


def page(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return zf.read(DOCUMENTATION).decode()


def members(fmu: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist() if i.filename != DOCUMENTATION}


@pytest.fixture
def copies(fmus, tmp_path) -> Path:
    """A private copy of the session's FMUs: these tests rewrite them."""
    out = tmp_path / "fmus"
    shutil.copytree(fmus, out)
    return out


@pytest.mark.parametrize("model", [s.model for s in FMUS])
def test_built_fmu_has_a_not_verified_page_with_its_variables(fmus, model):
    fmu = fmus / f"{model}.fmu"
    text = page(fmu)
    assert NOT_VERIFIED in text
    assert "<h2>Variables</h2>" in text
    for name, causality, variability, start, unit, description in variable_rows(fmu):
        cells = "".join(f"<td>{html.escape(c)}</td>" for c in (name, causality, variability, start, unit, description))
        assert f"<tr>{cells}</tr>" in text, name
    for _, anchor in PAGES[model].equations:
        assert f"docs/equations.md#{anchor}" in text
    assert fmu_tag(fmu) in text


def test_matching_summary_puts_every_verdict_on_the_tsmc_ndo_page(copies):
    summary = synthetic_summary(fmu_tag(copies / "TsmcNdoController.fmu"))
    done = embed_verdicts(copies, summary, verifier_tag=VERIFIER)
    assert done == {"MwipPlant": True, "TsmcNdoController": True, "TsmcController": False, "LqrController": False}
    text = page(copies / "TsmcNdoController.fmu")
    assert NOT_VERIFIED not in text
    for claim in summary["claims"]:
        row = f"<tr><td>{claim['id']}</td><td>{claim['verdict']}</td>"
        assert row in text, claim["id"]
        assert html.escape(claim["domain"]) in text
    assert "statement of A_positive &lt;with markup&gt;" in text
    assert summary["source_tag"] in text and "<td>profile</td><td>ci</td>" in text and "<td>seed</td><td>7</td>" in text
    # The plant carries the claims about the model, and names the page with all of them.
    plant = page(copies / "MwipPlant.fmu")
    assert "<td>A_positive</td>" in plant and "<td>internal_dynamics</td>" in plant
    assert "<td>observer_lmi</td>" not in plant and "TsmcNdoController.fmu" in plant
    # The baselines: honest.
    for model in ("TsmcController", "LqrController"):
        text = page(copies / f"{model}.fmu")
        assert NO_VERDICTS in text and NOT_VERIFIED in text and "<td>A_positive</td>" not in text


def test_summary_of_other_sources_is_refused(copies):
    fmu = copies / "TsmcNdoController.fmu"
    assert write_documentation(fmu, synthetic_summary(fmu_tag(fmu)), verifier_tag=VERIFIER) is True
    stale = synthetic_summary("000000000000")
    assert embed_verdicts(copies, stale, verifier_tag=VERIFIER) == dict.fromkeys([s.model for s in FMUS], False)
    for spec in FMUS:
        text = page(copies / f"{spec.model}.fmu")
        assert NOT_VERIFIED in text and "<td>A_positive</td>" not in text, spec.model
    assert "000000000000" in page(fmu) and "refused" in page(fmu)
    # A summary without a source tag (written before the rule) is refused too.
    untagged = synthetic_summary("")
    del untagged["source_tag"]
    assert write_documentation(fmu, untagged, verifier_tag=VERIFIER) is False


def test_summary_of_another_verification_is_refused(copies):
    """The FMU's own sources, judged by other verification code (or with no verifier tag to check): refused."""
    fmu = copies / "TsmcNdoController.fmu"
    matching = synthetic_summary(fmu_tag(fmu))
    assert write_documentation(fmu, matching, verifier_tag=VERIFIER) is True
    assert write_documentation(fmu, matching, verifier_tag="0123456789ab") is False
    assert NOT_VERIFIED in page(fmu) and VERIFIER in page(fmu) and "0123456789ab" in page(fmu)
    assert write_documentation(fmu, matching) is False  # no verifier tag given: nothing to check against
    older = {k: v for k, v in matching.items() if k != "verifier_tag"}
    assert write_documentation(fmu, older, verifier_tag=VERIFIER) is False


def test_summary_of_a_variant_is_refused(copies):
    """Verdicts computed with ``verify --set`` are about other parameter values than the FMU's start values."""
    fmu = copies / "TsmcNdoController.fmu"
    matching = synthetic_summary(fmu_tag(fmu))
    assert write_documentation(fmu, {**matching, "variant": {"set": {}, "box_given": False}}, verifier_tag=VERIFIER)
    varied = {**matching, "variant": {"set": {"controller.gamma": 5.0}, "box_given": False}}
    assert write_documentation(fmu, varied, verifier_tag=VERIFIER) is False
    assert NOT_VERIFIED in page(fmu) and "controller.gamma=5.0" in page(fmu)


def test_embedding_keeps_every_other_member_byte_identical(fmus, copies):
    summary = synthetic_summary(fmu_tag(copies / "TsmcNdoController.fmu"))
    embed_verdicts(copies, summary, verifier_tag=VERIFIER)
    for spec in FMUS:
        before, after = fmus / f"{spec.model}.fmu", copies / f"{spec.model}.fmu"
        assert members(after) == members(before), spec.model
        with zipfile.ZipFile(before) as a, zipfile.ZipFile(after) as b:
            infos = {i.filename: (i.compress_type, i.date_time) for i in a.infolist()}
            assert {i.filename: (i.compress_type, i.date_time) for i in b.infolist()} == infos
        assert page(after) != page(before) or spec.model in ("TsmcController", "LqrController")


def test_fmus_with_verdicts_stay_valid(copies):
    from fmpy.validation import validate_fmu

    embed_verdicts(copies, synthetic_summary(fmu_tag(copies / "TsmcNdoController.fmu")), verifier_tag=VERIFIER)
    exe = shutil.which("fmutool") or str(Path(sys.executable).parent / "fmutool")
    for spec in FMUS:
        fmu = copies / f"{spec.model}.fmu"
        assert list(validate_fmu(str(fmu))) == [], spec.model
        if Path(exe).exists():
            run = subprocess.run([exe, "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120)
            log = run.stdout + run.stderr
            assert run.returncode == 0 and "seems to be compliant with FMI-2.0" in log, log
            assert "No semantic error" in log and "ERROR" not in log and "WARNING" not in log, log


@pytest.mark.slow
@pytest.mark.xdist_group("verified")
def test_build_verified_embeds_the_verdicts(verified_fmus):
    out = verified_fmus
    text = page(out / "TsmcNdoController.fmu")
    assert NOT_VERIFIED not in text
    summary = json.loads((out / "verification" / "summary.json").read_text())
    assert summary["source_tag"] == fmu_tag(out / "TsmcNdoController.fmu")
    from verification.runner import verifier_tag

    assert summary["verifier_tag"] == verifier_tag()
    for claim in summary["claims"]:
        assert f"<tr><td>{claim['id']}</td><td>{claim['verdict']}</td>" in text
