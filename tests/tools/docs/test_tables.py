"""formation docs-tables: the committed tables equal fresh runs, and a changed table is named."""

from __future__ import annotations

from pathlib import Path

import pytest

from formation.tools.cli.main import main
from formation.tools.docs import generators  # noqa: F401  (registers the generators)
from formation.tools.docs.tables import REGISTRY, DocsTableError, TableSpec, doc_files, find_blocks, process

DOCS = Path(__file__).resolve().parents[3] / "docs"


def _differing(outcomes) -> list[str]:
    return [f"{o.path}:{o.line} {o.name}\n{o.diff}" for o in outcomes if o.changed]


def test_cheap_tables_in_the_docs_equal_a_fresh_run():
    """The sweep's points, the tutorial's runs, the 100 Hz table: about 20 s of runs."""
    outcomes = process(doc_files(DOCS), check=True, include_slow=False)
    cheap = {name for name, spec in REGISTRY.items() if not spec.slow}
    assert cheap <= {o.name for o in outcomes}, "every cheap generator is placed in some doc"
    assert not _differing(outcomes), "run `formation docs-tables`:\n" + "\n".join(_differing(outcomes))


@pytest.mark.slow  # runs by default; `-m "not slow"` leaves it out of a quick local run
def test_every_table_in_the_docs_equals_a_fresh_run():
    """All of them: Table 1 at 1 kHz over five seeds and under the budget, the held-out evaluation of
    the tuned gains (320 runs), their training ISE. The runs are made once, in one process pool;
    those of the cheap tables come from the test above (the generators keep them for the session)."""
    outcomes = process(doc_files(DOCS), check=True)
    assert set(REGISTRY) <= {o.name for o in outcomes}, "every generator is placed in some doc"
    assert not _differing(outcomes), "run `formation docs-tables`:\n" + "\n".join(_differing(outcomes))


# Tables outside markers are allowed only where the numbers are not deterministic: timings, and the
# tuning studies (Optuna's trials, their wall time); every other table of numbers is generated.
NOT_GENERATED = {
    "results.md": ("Pareto fronts: ISE against chattering", "Tuning time", "Speed (this 2-core machine"),
    "experiments.md": (),
    "tutorial.md": ("1. Install and run the paper's team",),  # the files of a run directory: no numbers
}


@pytest.mark.parametrize("name", sorted(NOT_GENERATED))
def test_every_table_of_numbers_is_between_markers(name):
    path = DOCS / name
    text = path.read_text(encoding="utf-8")
    inside = [(text.count("\n", 0, b.start), text.count("\n", 0, b.end)) for b in find_blocks(path, text)]
    heading, loose = "", []
    for n, line in enumerate(text.split("\n")):
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
        if line.startswith("|---") and not any(lo <= n < hi for lo, hi in inside):
            if not heading.startswith(NOT_GENERATED[name]):
                loose.append(f"{path}:{n + 1}: a table under '{heading}' with no <!-- table:NAME --> markers")
    assert not loose, "\n".join(loose)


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
