"""``rerun rrd verify`` on a recording: does the file load, footer included."""

from __future__ import annotations

import subprocess
from pathlib import Path

from formation.tools.viewer.processes import ViewerError, _child_env, rerun_executable, resolve_recording


class VerifyError(ViewerError):
    """``rerun rrd verify`` rejected a file; the message holds its output."""


def verify(rrd: Path, *, check_footer: bool = True, timeout_s: float = 300.0) -> None:
    """Check that ``rrd`` (a ``.rrd`` file or a run directory) loads: ``rerun rrd verify FILE``.

    Raises :class:`VerifyError` with its output when it fails, or when it verified no file at all (rerun
    0.41 passes an empty or non-RRD text file that way). ``check_footer=False`` for files written with
    ``write_footer=False`` (then a truncated file also passes: only the footer tells the end is there).
    """
    path = resolve_recording(rrd)
    args = [str(rerun_executable()), "rrd", "verify", "--check-footers", "true" if check_footer else "false", str(path)]
    try:
        done = subprocess.run(
            args, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout_s, env=_child_env()
        )
    except subprocess.TimeoutExpired as exc:
        raise VerifyError(f"rerun rrd verify {path}: no answer within {timeout_s:g} s") from exc
    output = "\n".join(s.strip() for s in (done.stdout, done.stderr) if s.strip())
    if done.returncode != 0:
        raise VerifyError(f"rerun rrd verify {path} failed (exit code {done.returncode}):\n{output}")
    if "1 file verified without error" not in output:
        raise VerifyError(f"rerun rrd verify {path} verified nothing (not a Rerun recording?):\n{output}")
