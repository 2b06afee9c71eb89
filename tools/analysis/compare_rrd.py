"""compare.rrd: the compared runs as separate Rerun recordings of one application id.

The Rerun viewer shows recordings of one application id as related, with one shared blueprint, but
draws one recording at a time (select it in the recordings panel). So the file holds:

- one recording per run (recording id ``compare-run-<label>``, named after the run): ``errors/E``,
  ``errors/<id>`` (e_x, e_y), ``control/u/<id>``, ``world/paths`` (every robot's whole path) and
  ``world/robots`` (the robots at 20 frames per simulated second);
- one overlay recording (``compare-0-overlay``, first in the file so the viewer opens it) in which
  every run is a child entity (``errors/E/<label>``, ``errors/<id>/<label>``, ``world/paths/<label>``,
  ``world/robots/<label>``), so the same views draw all runs on top of each other.

Each recording is written by its own ``rr.RecordingStream`` to a file; ``rerun rrd merge`` joins the
files (plain concatenation of .rrd files is not a valid .rrd: the reader fails a CRC check).
Timeline: ``sim_time`` (s from the start of each run).
"""

from __future__ import annotations

import re
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from formation.rundir import Run, RunDirError

APPLICATION_ID = "formation-hil-compare"
SIM_TIME = "sim_time"
SCENE_HZ = 20.0
PALETTE = np.array(
    [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)], dtype=np.uint8
)


def entity_name(label: str) -> str:
    """A label as one entity path part (letters, digits, - and _)."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", label).strip("_") or "run"


def blueprint() -> rrb.Blueprint:
    ts = rrb.TimeSeriesView
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="Paths and robots", origin="/world"),
            rrb.Vertical(
                ts(name="E(t) (m)", origin="/errors/E"),
                ts(name="Formation errors e_i (m)", origin="/errors", contents=["$origin/**", "- /errors/E/**"]),
                ts(name="Commanded u (m/s^2)", origin="/control/u"),
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def _ns(t_s: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t_s, float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _scalars(rec: rr.RecordingStream, entity: str, t_s: np.ndarray, values: np.ndarray) -> None:
    n = len(t_s)
    if n == 0:
        return
    values = np.asarray(values, float).reshape(n, -1)
    cols = rr.Scalars.columns(scalars=values.reshape(-1)).partition(np.full(n, values.shape[1]))
    rec.send_columns(entity, indexes=[rr.TimeColumn(SIM_TIME, duration=_ns(t_s))], columns=cols)


def _log_run(rec: rr.RecordingStream, run: Run, suffix: str, colour: np.ndarray, label: str) -> None:
    """One run's entities; ``suffix`` is "" (own recording) or "/<label>" (overlay recording)."""
    t, states, errors = run.time_s, run.array("states"), run.errors_m
    rec.log(f"errors/E{suffix}", rr.SeriesLines(names=[f"E {label}"], colors=[colour]), static=True)
    _scalars(rec, f"errors/E{suffix}", t, run.E_m)
    for k, robot in enumerate(run.follower_ids):
        names = [f"robot {robot} e_x {label}", f"robot {robot} e_y {label}"]
        rec.log(f"errors/{robot}{suffix}", rr.SeriesLines(names=names, colors=[colour, colour // 2]), static=True)
        _scalars(rec, f"errors/{robot}{suffix}", t, errors[:, k, :])
    if "u" in run.series and "time_control" in run.series:
        for k, robot in enumerate(run.follower_ids):
            names = [f"robot {robot} u_x {label}", f"robot {robot} u_y {label}"]
            rec.log(
                f"control/u/{robot}{suffix}", rr.SeriesLines(names=names, colors=[colour, colour // 2]), static=True
            )
            _scalars(rec, f"control/u/{robot}{suffix}", run.series["time_control"], run.series["u"][:, k, :])
    paths = [states[:, i, :2] for i in range(states.shape[1])]
    labels = [f"{label} {r}" for r in run.robot_ids]
    rec.log(f"world/paths{suffix}", rr.LineStrips2D(paths, colors=[colour], radii=0.003, labels=labels), static=True)
    # The scene at SCENE_HZ: the first sample in each 1/SCENE_HZ slot of sim_time.
    slots = np.floor(np.asarray(t) * SCENE_HZ + 1e-9).astype(np.int64)
    take = np.nonzero(np.r_[True, np.diff(slots) != 0])[0] if len(t) else np.array([], int)
    if take.size:
        n_robots = states.shape[1]
        rec.log(f"world/robots{suffix}", rr.Points2D.from_fields(colors=[colour], radii=0.02), static=True)
        cols = rr.Points2D.columns(positions=states[take, :, :2].reshape(-1, 2)).partition(np.full(take.size, n_robots))
        rec.send_columns(
            f"world/robots{suffix}", indexes=[rr.TimeColumn(SIM_TIME, duration=_ns(t[take]))], columns=cols
        )


def _write(path: Path, recording_id: str, name: str, fill) -> Path:
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    try:
        rec.set_sinks(rr.FileSink(str(path)), default_blueprint=blueprint())
        rec.send_recording_name(name)
        fill(rec)
        rec.flush()
    finally:
        rec.disconnect()
    return path


def write_compare_rrd(runs: Sequence[Run], labels: Sequence[str], path: Path) -> Path:
    """Write ``path``: one recording per run plus the overlay recording (see the module docstring)."""
    from formation.tools.viewer.processes import rerun_executable

    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="compare-rrd-", dir=path.parent) as tmp:

        def overlay(rec: rr.RecordingStream) -> None:
            for i, (run, label) in enumerate(zip(runs, labels)):
                _log_run(rec, run, f"/{entity_name(label)}", PALETTE[i % len(PALETTE)], label)

        name = "overlay: " + " vs ".join(labels)
        parts = [_write(Path(tmp) / "overlay.rrd", "compare-0-overlay", name, overlay)]
        for i, (run, label) in enumerate(zip(runs, labels)):
            colour = PALETTE[i % len(PALETTE)]
            parts.append(
                _write(
                    Path(tmp) / f"{i}.rrd",
                    f"compare-run-{entity_name(label)}",
                    label,
                    lambda rec, run=run, colour=colour, label=label: _log_run(rec, run, "", colour, label),
                )
            )

        proc = subprocess.run(
            [str(rerun_executable()), "rrd", "merge", "-o", str(path), *map(str, parts)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            raise RunDirError(f"{path}: rerun rrd merge failed: {last}")
    return path
