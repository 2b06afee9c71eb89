"""Compatibility module: the recorder now lives in :mod:`formation.tools.recording.recorder`
(TeamRecorder, record_run), :mod:`~formation.tools.recording.layout` (names, colours, blueprint) and
:mod:`~formation.tools.recording.readback` (reading a .rrd back). Import from
``formation.tools.recording`` instead; this module goes once nothing imports it."""

from formation.tools.recording.layout import APPLICATION_ID, HEALTH_COLOURS, SIM_TIME, WALL_TIME
from formation.tools.recording.readback import entity_paths, read_scalars, row_count
from formation.tools.recording.recorder import SCENE_HZ, TeamRecorder, record_run

__all__ = [
    "TeamRecorder",
    "record_run",
    "read_scalars",
    "entity_paths",
    "row_count",
    "APPLICATION_ID",
    "SCENE_HZ",
    "HEALTH_COLOURS",
    "SIM_TIME",
    "WALL_TIME",
]
