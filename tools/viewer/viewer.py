"""Compatibility module: the viewer tools now live in :mod:`formation.tools.viewer.processes`
(starting and ending rerun processes, :func:`view`, :class:`LiveServer`),
:mod:`~formation.tools.viewer.snapshot` (headless PNG) and :mod:`~formation.tools.viewer.verify`.
Import from ``formation.tools.viewer`` instead; this module goes once nothing imports it."""

from formation.tools.viewer.processes import (
    LOOPBACK,
    RECORDING_FILE,
    LiveServer,
    RecordingNotFoundError,
    ViewerError,
    _is_alive,
    _Viewer,
    free_port,
    has_display,
    rerun_executable,
    resolve_recording,
    view,
    web_viewer_url,
)
from formation.tools.viewer.snapshot import (
    VULKAN_HINT,
    SnapshotError,
    png_is_single_colour,
    png_pixels,
    png_size,
    snapshot,
)
from formation.tools.viewer.verify import VerifyError, verify

__all__ = [
    "LOOPBACK",
    "RECORDING_FILE",
    "VULKAN_HINT",
    "LiveServer",
    "RecordingNotFoundError",
    "SnapshotError",
    "VerifyError",
    "ViewerError",
    "_Viewer",
    "_is_alive",
    "free_port",
    "has_display",
    "png_is_single_colour",
    "png_pixels",
    "png_size",
    "rerun_executable",
    "resolve_recording",
    "snapshot",
    "verify",
    "view",
    "web_viewer_url",
]
