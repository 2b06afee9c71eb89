"""Looking at recordings: :mod:`.processes` (rerun viewers we start and end: ``view``, the live web
viewer), :mod:`.snapshot` (a PNG without a display: ``snapshot.snapshot``), :mod:`.verify`
(``rerun rrd verify``: ``verify.verify``).

The functions ``snapshot`` and ``verify`` are not re-exported here: they would hide the modules of
the same name."""

from formation.tools.viewer.processes import (
    LiveServer,
    RecordingNotFoundError,
    ViewerError,
    free_port,
    has_display,
    resolve_recording,
    view,
    web_viewer_url,
)
from formation.tools.viewer.snapshot import VULKAN_HINT, SnapshotError, png_is_single_colour, png_size
from formation.tools.viewer.verify import VerifyError

__all__ = [
    "VULKAN_HINT",
    "LiveServer",
    "RecordingNotFoundError",
    "SnapshotError",
    "VerifyError",
    "ViewerError",
    "free_port",
    "has_display",
    "png_is_single_colour",
    "png_size",
    "resolve_recording",
    "view",
    "web_viewer_url",
]
