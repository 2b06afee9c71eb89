"""Output directories of the analysis commands: never mix two results, never write into a run."""

from __future__ import annotations

import shutil
from pathlib import Path


class OutDirError(ValueError):
    """An output directory cannot be used; the message names it and the fix."""


def prepare_out(out: Path, overwrite: bool, command: str) -> Path:
    """Create ``out``; refuse a non-empty one unless ``overwrite`` (which clears it).

    A run directory (one holding metrics.json) is never cleared: the analysis would destroy its input.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutDirError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if (out / "metrics.json").exists():
            raise OutDirError(f"{out}: is a run directory; give {command} another --out")
        if not overwrite:
            raise OutDirError(f"{out}: not empty; give --overwrite to clear it, or another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out
