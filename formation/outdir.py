"""Output directories of the commands that write one: never mix two runs in one directory.

``prepare_out(DIR, overwrite)`` makes DIR an empty directory: a missing one is created, an empty one
is used, a non-empty one is refused (one line naming it and the fix) unless ``overwrite``, which
clears it first. Commands that resume into their own directory by design (``sweep``, ``tune``) pass
``resumable``: a directory it accepts is kept as it is. Commands that read runs (``compare``,
``export``, ``plot``) pass ``reads_runs``: a run directory (one holding metrics.json) is never
cleared for them, not even with ``overwrite``, since it is what they read.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from .errors import BadInput

__all__ = ["OutDirError", "prepare_out"]


class OutDirError(BadInput):
    """An output directory cannot be used; the message names it and the fix."""


def _protected(path: Path) -> str | None:
    """Why clearing ``path`` would be a disaster rather than a fresh start (None: it would not)."""
    resolved = path.resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        return "it is the current directory or one of its parents"
    if resolved == Path.home().resolve() or resolved == Path(resolved.anchor):
        return "it is the home or root directory"
    if (resolved / ".git").exists():
        return "it holds a git repository"
    return None


def prepare_out(
    path: Path | str,
    overwrite: bool = False,
    *,
    option: str = "--out",
    resumable: Callable[[Path], bool] | None = None,
    reads_runs: str | None = None,
) -> Path:
    """Return ``path`` as a directory ready for a command's results.

    A non-empty directory is refused with an :class:`OutDirError` (exit code 2) unless
    ``overwrite`` (which deletes its contents first) or ``resumable(path)`` says the directory holds
    this very command's earlier results (then it is kept for resuming). A directory that is the
    current directory, one of its parents, the home directory or a git checkout is never cleared;
    with ``reads_runs`` (the command's name, e.g. ``"formation export"``) neither is a run directory.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutDirError(f"{option} {path}: exists and is not a directory")
    if path.is_dir() and any(path.iterdir()):
        if reads_runs is not None and (path / "metrics.json").exists():
            raise OutDirError(f"{path}: is a run directory; give {reads_runs} another {option}")
        if overwrite:
            why = _protected(path)
            if why is not None:
                raise OutDirError(f"{option} {path}: will not clear it with --overwrite: {why}")
            shutil.rmtree(path)
        elif resumable is None or not resumable(path):
            raise OutDirError(
                f"{option} {path}: not empty (it would mix two runs); give --overwrite to clear it, or another {option}"
            )
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent that is a file, no permission, a read-only file system
        raise OutDirError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
    return path
