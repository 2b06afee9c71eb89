"""Tables of deterministic numbers in the docs, regenerated from fresh runs (``formation docs-tables``).

A generated table sits between two marker comments in a Markdown file::

    <!-- table:experiments-delay -->
    | delay on every link | SOCA | ... |
    ...
    <!-- /table:experiments-delay -->

Everything between the markers belongs to the generator registered under that name (see
:mod:`.generators`); edit the generator, never the table. ``regenerate`` rewrites the tables;
``check`` only compares and names every table that differs. Generators run in-process, lockstep,
with fixed seeds, so their output is the same on every machine: a difference means the code changed
the numbers (or someone edited a table by hand).

Register a table with::

    @table("results-table1", slow=True, needs=reproduce_jobs)
    def results_table1() -> str: ...   # the Markdown between the markers, ending in a newline

``needs`` (optional) returns the runs the table is made of (hashable jobs, see :mod:`.generators`);
``process`` makes the runs of every table it is about to generate at once, in one process pool,
before it formats any, so tables that share runs make them once and the cores stay busy.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from formation.errors import BadInput

MARKER = re.compile(r"<!-- (/?)table:([A-Za-z0-9][A-Za-z0-9_.-]*) -->")


class DocsTableError(BadInput):
    """A marker problem (unmatched, unknown name); the message names the file, line and table."""


@dataclass(frozen=True)
class TableSpec:
    name: str
    generate: Callable[[], str]
    slow: bool  # tens of seconds of runs: skipped by `formation docs-tables --cheap` (the test checks every table)
    doc: str
    needs: Callable[[], list] | None = None  # the runs the table is made of (made at once by process)


REGISTRY: dict[str, TableSpec] = {}


def table(
    name: str, slow: bool = False, needs: Callable[[], list] | None = None
) -> Callable[[Callable[[], str]], Callable[[], str]]:
    """Decorator: register ``fn() -> markdown`` as the generator of the table ``name``."""

    def add(fn: Callable[[], str]) -> Callable[[], str]:
        if name in REGISTRY:
            raise ValueError(f"table {name!r} registered twice")
        REGISTRY[name] = TableSpec(name, fn, slow, (fn.__doc__ or "").strip().split("\n")[0], needs)
        return fn

    return add


@dataclass(frozen=True)
class Block:
    """One marked table in one file: its name and the text between the markers (0-based char span)."""

    path: Path
    name: str
    start: int  # first char after the opening marker's line
    end: int  # first char of the closing marker
    line: int  # 1-based line of the opening marker


def find_blocks(path: Path, text: str) -> list[Block]:
    """Every marked table of ``text``; DocsTableError on unmatched or nested markers."""
    blocks: list[Block] = []
    open_: tuple[str, int, int] | None = None
    for m in MARKER.finditer(text):
        closing, name = m.group(1) == "/", m.group(2)
        line = text.count("\n", 0, m.start()) + 1
        if not closing:
            if open_ is not None:
                raise DocsTableError(f"{path}:{line}: table {name!r} opens inside table {open_[0]!r}")
            eol = text.find("\n", m.end())
            open_ = (name, len(text) if eol < 0 else eol + 1, line)
        else:
            if open_ is None or open_[0] != name:
                raise DocsTableError(f"{path}:{line}: closing marker of table {name!r} without its opening marker")
            blocks.append(Block(path, name, open_[1], m.start(), open_[2]))
            open_ = None
    if open_ is not None:
        raise DocsTableError(f"{path}:{open_[2]}: table {open_[0]!r} has no closing marker <!-- /table:{open_[0]} -->")
    return blocks


def doc_files(docs_dir: Path) -> list[Path]:
    return sorted(Path(docs_dir).glob("*.md"))


@dataclass(frozen=True)
class Outcome:
    path: Path
    name: str
    line: int
    changed: bool
    diff: str


def process(
    files: Iterable[Path],
    names: set[str] | None = None,
    check: bool = False,
    include_slow: bool = True,
    report: Callable[[Outcome], None] | None = None,
) -> list[Outcome]:
    """Regenerate (or, with ``check``, only compare) the marked tables of ``files``.

    ``names``: only these tables; ``include_slow=False`` skips generators registered as slow. The
    runs of every chosen table are made first, at once (see ``needs``); a generator used by several
    blocks runs once. ``report`` is called with each outcome as soon as it is known. A file is
    rewritten once all its tables are generated.
    """
    from . import generators  # registers the generators

    outcomes: list[Outcome] = []
    cache: dict[str, str] = {}
    work: list[tuple[Path, str, list[Block]]] = []
    for path in files:
        text = path.read_text(encoding="utf-8")
        blocks = find_blocks(path, text)
        for b in blocks:
            if b.name not in REGISTRY:
                known = ", ".join(sorted(REGISTRY))
                raise DocsTableError(f"{path}:{b.line}: table {b.name!r} has no generator (known: {known})")
        chosen = [
            b for b in blocks if (names is None or b.name in names) and (include_slow or not REGISTRY[b.name].slow)
        ]
        work.append((path, text, chosen))
    specs = {b.name: REGISTRY[b.name] for _, _, chosen in work for b in chosen}
    generators.prefetch(job for spec in specs.values() if spec.needs is not None for job in spec.needs())
    for path, text, chosen in work:
        new_text, pos = [], 0
        for b in chosen:
            if b.name not in cache:
                cache[b.name] = _normalise(REGISTRY[b.name].generate())
            fresh, old = cache[b.name], text[b.start : b.end]
            changed = old != fresh
            diff = ""
            if changed:
                diff = "".join(
                    difflib.unified_diff(
                        old.splitlines(True), fresh.splitlines(True), f"{path} (committed)", f"{b.name} (fresh)", n=0
                    )
                )
            outcomes.append(Outcome(path, b.name, b.line, changed, diff))
            if report is not None:
                report(outcomes[-1])
            new_text += [text[pos : b.start], fresh]
            pos = b.end
        new_text.append(text[pos:])
        if not check and any(o.changed for o in outcomes if o.path == path):
            path.write_text("".join(new_text), encoding="utf-8")
    return outcomes


def _normalise(markdown: str) -> str:
    return markdown.strip("\n") + "\n"
