"""formation docs-tables: the committed tables equal fresh runs, and a changed table is named."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from formation.tools.cli.main import main
from formation.tools.docs import generators  # noqa: F401  (registers the generators)
from formation.tools.docs.tables import REGISTRY, DocsTableError, TableSpec, doc_files, find_blocks, process

DOCS = Path(__file__).resolve().parents[3] / "docs"


def test_cheap_tables_in_the_docs_equal_a_fresh_run():
    outcomes = process(doc_files(DOCS), check=True, include_slow=False)
    cheap = {name for name, spec in REGISTRY.items() if not spec.slow}
    assert cheap <= {o.name for o in outcomes}, "every cheap generator is placed in some doc"
    differing = [f"{o.path}:{o.line} {o.name}\n{o.diff}" for o in outcomes if o.changed]
    assert not differing, "run `formation docs-tables`:\n" + "\n".join(differing)


ALL = os.environ.get("FORMATION_DOCS_TABLES_ALL")


@pytest.mark.slow
@pytest.mark.skipif(not ALL, reason="minutes of runs: set FORMATION_DOCS_TABLES_ALL=1")
def test_every_table_in_the_docs_equals_a_fresh_run():
    differing = [o.name for o in process(doc_files(DOCS), check=True) if o.changed]
    assert not differing


@pytest.fixture
def toy(monkeypatch, tmp_path):
    """A registered toy table and a doc that places it between two paragraphs."""
    monkeypatch.setitem(REGISTRY, "toy", TableSpec("toy", lambda: "| a |\n|---|\n| 42 |\n", False, "toy"))
    doc = tmp_path / "docs" / "page.md"
    doc.parent.mkdir()
    doc.write_text("before\n\n<!-- table:toy -->\n| a |\n|---|\n| 41 |\n<!-- /table:toy -->\n\nafter\n")
    return doc


def test_check_names_the_table_and_leaves_the_file(toy, capsys):
    before = toy.read_text()
    assert main(["docs-tables", "--check", "--docs", str(toy.parent)]) == 1
    captured = capsys.readouterr()
    assert f"{toy}:3: table toy: differs" in captured.out
    assert "1 table(s) differ from a fresh run: toy" in captured.err and "-| 41 |" in captured.err
    assert toy.read_text() == before


def test_regenerate_rewrites_only_between_the_markers(toy):
    assert main(["docs-tables", "--docs", str(toy.parent)]) == 0
    assert toy.read_text() == "before\n\n<!-- table:toy -->\n| a |\n|---|\n| 42 |\n<!-- /table:toy -->\n\nafter\n"
    assert main(["docs-tables", "--check", "--docs", str(toy.parent)]) == 0


def test_marker_mistakes_are_named(tmp_path, capsys):
    doc = tmp_path / "x.md"
    for text, message in (
        ("<!-- table:nosuch -->\n<!-- /table:nosuch -->\n", "table 'nosuch' has no generator"),
        ("<!-- table:tutorial-compare -->\n| a |\n", "has no closing marker"),
        ("<!-- /table:tutorial-compare -->\n", "without its opening marker"),
    ):
        doc.write_text(text)
        with pytest.raises(DocsTableError, match=message):
            process([doc], check=True)
        assert main(["docs-tables", "--check", "--docs", str(tmp_path)]) == 2
        assert f"{doc}:1:" in capsys.readouterr().err


def test_markers_are_found_with_their_lines(tmp_path):
    text = "a\n<!-- table:one -->\nx\n<!-- /table:one -->\nb\n<!-- table:two -->\n<!-- /table:two -->\n"
    blocks = find_blocks(tmp_path / "d.md", text)
    assert [(b.name, b.line, text[b.start : b.end]) for b in blocks] == [("one", 2, "x\n"), ("two", 6, "")]
