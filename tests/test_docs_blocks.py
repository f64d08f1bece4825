"""The README's and the docs' generated blocks are what their commands write from the committed results.

Every comparison the README and the docs state lives in such a block (or quotes one); a block that no longer
matches its rows fails here, naming the command that rewrites it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # benchmarks/ is not an installed package
    sys.path.insert(0, str(REPO))

from benchmarks.blocks import read_block, same_block, write_block  # noqa: E402
from benchmarks.ope import report as ope_report  # noqa: E402
from benchmarks.optuna import recheck  # noqa: E402
from benchmarks.peers import report as peers_report  # noqa: E402
from benchmarks.thesis.report import DOC_BEGIN, stale_blocks  # noqa: E402

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_thesis_report_blocks_are_what_the_rows_give(doc):
    assert stale_blocks(doc) == [], (
        f"{doc.name}: rewrite with python -m benchmarks.thesis --report --protocol P --docs {doc} TABLE..."
    )


RECHECK_DOCS = [doc for doc in DOCS if recheck.BLOCK_BEGIN in doc.read_text()]


def test_the_optuna_rechecks_are_quoted_where_the_studies_are_discussed():
    assert {d.name for d in RECHECK_DOCS} == {"guide.md", "zoo.md"}


@pytest.mark.parametrize("doc", RECHECK_DOCS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_optuna_recheck_blocks_are_what_the_json_files_give(doc):
    assert same_block(doc, recheck.BLOCK_BEGIN, recheck.BLOCK_END, recheck.markdown()), (
        f"{doc.name}: rewrite with python benchmarks/optuna/recheck.py --docs {doc}"
    )


def test_the_readme_has_the_blocks_its_results_come_from():
    text = (REPO / "README.md").read_text()
    for protocol in ("converged", "quick"):
        assert DOC_BEGIN.format(protocol=protocol) in text
    assert "<!-- main-job: begin" in text


def test_a_block_is_rewritten_in_place_and_a_missing_marker_is_named(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("head\n<!-- b -->\nold\n<!-- e -->\ntail\n")
    write_block(doc, "<!-- b -->", "<!-- e -->", "new body")
    assert doc.read_text() == "head\n<!-- b -->\n\nnew body\n\n<!-- e -->\ntail\n"
    assert same_block(doc, "<!-- b -->", "<!-- e -->", "new body\n")
    assert not same_block(doc, "<!-- b -->", "<!-- e -->", "other")
    with pytest.raises(ValueError, match=r"doc.md: expected one '<!-- x -->' line followed by one"):
        read_block(doc, "<!-- x -->", "<!-- e -->")


def test_the_peers_block_is_what_the_rows_give():
    doc = REPO / "docs" / "thesis.md"
    assert same_block(doc, peers_report.BLOCK_BEGIN, peers_report.BLOCK_END, peers_report.markdown()), (
        "docs/thesis.md: rewrite with python benchmarks/peers/report.py --docs docs/thesis.md"
    )


OPE_DOCS = [doc for doc in DOCS if ope_report.BLOCK_BEGIN in doc.read_text()]


def test_the_ope_benchmark_is_shown_in_docs_ope_and_summarised_in_the_readme():
    assert {d.relative_to(REPO).as_posix() for d in OPE_DOCS} == {"docs/ope.md"}
    readme = REPO / "README.md"
    assert same_block(readme, ope_report.SUMMARY_BEGIN, ope_report.SUMMARY_END, ope_report.summary()), (
        "README.md: rewrite with python -m benchmarks.ope.report --summary README.md"
    )


@pytest.mark.parametrize("doc", OPE_DOCS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_the_ope_benchmark_blocks_are_what_the_rows_give(doc):
    assert same_block(doc, ope_report.BLOCK_BEGIN, ope_report.BLOCK_END, ope_report.markdown()), (
        f"{doc.name}: rewrite with python -m benchmarks.ope.report --docs {doc.relative_to(REPO)}"
    )
