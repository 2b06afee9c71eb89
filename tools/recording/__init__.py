"""Rerun recordings of team runs: :mod:`.layout` (what a recording holds and how it is shown),
:mod:`.recorder` (TeamRecorder, record_run), :mod:`.readback` (reading a .rrd back)."""

from formation.tools.recording.layout import APPLICATION_ID, HEALTH_COLOURS, SIM_TIME, WALL_TIME
from formation.tools.recording.readback import (
    blueprint_timeline,
    chunk_count,
    entity_paths,
    read_scalars,
    read_table,
    row_count,
    timelines,
)
from formation.tools.recording.recorder import SCENE_HZ, TeamRecorder, record_run

__all__ = [
    "TeamRecorder",
    "record_run",
    "read_scalars",
    "read_table",
    "entity_paths",
    "row_count",
    "timelines",
    "chunk_count",
    "blueprint_timeline",
    "APPLICATION_ID",
    "SCENE_HZ",
    "HEALTH_COLOURS",
    "SIM_TIME",
    "WALL_TIME",
]
