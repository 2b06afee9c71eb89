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
    """The sweep's points, the tutorial's runs, the 100 Hz table, control.md's and robots.md's runs:
    about 30 s of runs."""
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


# Tables outside markers are allowed only where the numbers are not deterministic (timings, the
# tuning studies: Optuna's trials and their wall time) and where a table is not a result at all
# (configuration, keys and defaults, layouts, meanings); every other table of numbers is generated.
# Per doc under docs/ (each one must be listed): the headings (prefixes) whose tables are exempt, or
# a table's header row (an entry starting with "|") where one section mixes both kinds.
NOT_GENERATED = {
    "api.md": ("The Python API",),  # functions and fields
    "architecture.md": ("Information: who knows what",),
    "benchmarks.md": ("`formation bench", "The compiled physics", "The monitor's memory"),  # timings
    "control.md": (
        "State and parameters",  # the robot's parameters
        "| robot | 1 | 2 | 3 | 4 | 5 | leader 6 |",  # the paper's formation and initial positions
        "| class | operator | scheme | error |",  # the two operators
        "6. Formation laws",  # the laws' names
        "| key | default | meaning |",  # adfoftsmc's gains
        "| law | gain | default | unit |",  # the baselines' gains
        "Age rules",
        "Hop counts",
        "10. Metrics",  # the two conventions' definitions
        "Where the paper is corrected",
    ),
    "experiments.md": (),
    "laws.md": ("What a law is given", "What it returns"),
    "results.md": ("Pareto fronts: ISE against chattering", "Tuning time", "Speed (this 2-core machine"),
    "robots.md": (
        "| | value | why |",  # the TurtleBot3 scenario's parameters
        "Would this run on hardware?",  # metrics.json's fields
        "Measured",  # the bridge's latencies: timings
    ),
    "ros2.md": ("The layout followed",),  # keys and the pinned type hashes
    "scenario.md": (
        "Quick start",  # the built-ins' rates
        "Top-level keys",
        "`[",  # every table of keys
        "Link fault keys",
        "What the validator rejects",
        "Command-line overrides",
        "Sweep specs",
    ),
    "security.md": ("Threat model", "What complements it", "Flood: what invalid traffic costs", "Cost"),  # timings
    "tutorial.md": ("1. Install and run the paper's team",),  # the files of a run directory: no numbers
    "wire-contract.md": ("Roles", "Envelope", "Keys, owners and rates", "`", "Rejections"),  # the contract
}


def loose_tables(path: Path, exempt: tuple[str, ...]) -> list[str]:
    """The tables of ``path`` outside markers and not exempt (by heading prefix or header row)."""
    text = path.read_text(encoding="utf-8")
    inside = [(text.count("\n", 0, b.start), text.count("\n", 0, b.end)) for b in find_blocks(path, text)]
    rows = tuple(e for e in exempt if e.startswith("|"))
    headings = tuple(e for e in exempt if not e.startswith("|"))
    heading, loose, fenced, previous = "", [], False, ""
    for n, line in enumerate(text.split("\n")):
        if line.startswith("```"):
            fenced = not fenced
        if line.startswith("#") and not fenced:
            heading = line.lstrip("#").strip()
        if line.startswith("|---") and not any(lo <= n < hi for lo, hi in inside):
            if not (heading.startswith(headings) or previous.strip() in rows):
                loose.append(f"{path}:{n + 1}: a table under '{heading}' with no <!-- table:NAME --> markers")
        previous = line
    return loose


@pytest.mark.parametrize("name", sorted(p.name for p in doc_files(DOCS)))
def test_every_table_of_numbers_is_between_markers(name):
    assert name in NOT_GENERATED, f"docs/{name}: list it in NOT_GENERATED (with the headings of its non-result tables)"
    loose = loose_tables(DOCS / name, NOT_GENERATED[name])
    assert not loose, "\n".join(loose)


def test_a_loose_table_of_results_is_found(tmp_path):
    doc = tmp_path / "page.md"
    doc.write_text(
        "## Settings\n\n| key | default |\n|---|---|\n| k | 1 |\n\n## Results\n\n```sh\n# Settings\n```\n\n"
        "| law | ISE |\n|---|---|\n| soca | 2452 |\n\n| law | gain |\n|---|---|\n| soca | 6 |\n"
    )
    assert loose_tables(doc, ("Settings", "| law | gain |")) == [
        f"{doc}:14: a table under 'Results' with no <!-- table:NAME --> markers"
    ]
    assert all(exempt in NOT_GENERATED for exempt in ("control.md", "robots.md"))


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
