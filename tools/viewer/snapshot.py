"""A PNG of a recording on a machine without a display.

:func:`snapshot` starts Rerun's headless viewer (``rerun --headless``) on a free port of 127.0.0.1,
opens the recording through :class:`rerun.experimental.ViewerClient`, waits until it is loaded and
its default blueprint laid out, moves the time cursor to the end of the recording's sim_time (so the
trails show the whole run), waits until the picture has settled and saves it. It needs a Vulkan
driver: on a machine without a GPU, the Debian package ``mesa-vulkan-drivers`` (lavapipe, a software
rasteriser).

Why "settled": rerun 0.41 opens a .rrd with a footer through its own catalog and fetches the chunks
a view needs on demand, after the file counts as loaded. When the cursor moves, a view whose chunks
are still on their way is drawn empty with a spinner for a few frames, longer the more chunks the
file has (the monitor's wall-clock recordings had 2 200). The first screenshot after the move can be
one of those frames, so a screenshot is accepted only when the next one is identical.
"""

from __future__ import annotations

import contextlib
import io
import logging
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any

from formation.tools.viewer.processes import (
    LOOPBACK,
    RecordingNotFoundError,  # noqa: F401  (raised through resolve_recording; documented here)
    ViewerError,
    _exit_on_hangup,
    _tail,
    _Viewer,
    free_port,
    rerun_executable,
    resolve_recording,
)

log = logging.getLogger(__name__)

VULKAN_HINT = (
    "Rerun's headless viewer needs Vulkan: install the Debian package mesa-vulkan-drivers "
    "(software Vulkan, no GPU needed; `sudo apt-get install mesa-vulkan-drivers`) or a GPU driver with Vulkan"
)
_GRAPHICS_FAILURES = ("render context", "graphics adapter", "no suitable adapter", "vulkan", "wgpu")
POLL_S = 0.25  # how often the viewer's state is polled while it loads
SETTLE_POLL_S = 0.3  # between two screenshots that must agree
PREFERRED_TIMELINE = "sim_time"  # the timeline a snapshot shows when the recording has it


class SnapshotError(ViewerError):
    """The headless viewer could not render a screenshot (missing Vulkan, timeout, blank image, ...)."""


# --- PNG checks ---------------------------------------------------------------------------------


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PNG, read from its header."""
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise ValueError("not a PNG image")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def png_pixels(data: bytes) -> bytes:
    """The RGBA pixels of a PNG (to compare two images, whatever their encoding)."""
    from PIL import Image  # a dependency of rerun-sdk

    with Image.open(io.BytesIO(data)) as img:
        return img.convert("RGBA").tobytes()


def png_is_single_colour(data: bytes) -> bool:
    """True if every pixel of the PNG has the same colour (what a viewer that drew nothing produces)."""
    from PIL import Image  # a dependency of rerun-sdk

    with Image.open(io.BytesIO(data)) as img:
        extrema = img.getextrema()
    bands = extrema if isinstance(extrema[0], tuple) else (extrema,)
    return all(lo == hi for lo, hi in bands)


# --- snapshot ----------------------------------------------------------------------------------


def snapshot(rrd: Path, png: Path, width: int = 1600, height: int = 900, timeout_s: float = 60) -> Path:
    """Render a screenshot of the recording ``rrd`` (a ``.rrd`` file or a run directory) to ``png``.

    The whole viewer window is captured at ``width`` x ``height`` pixels, with the recording's default
    blueprint and the time cursor at the end of its sim_time (of its current timeline without one), once
    the picture has settled. Works without a display (Rerun's headless
    viewer on 127.0.0.1, software Vulkan is enough). The viewer is ended on every exit path, and killed
    when ``timeout_s`` (s, for the whole call) runs out. Returns ``png``.

    Raises :class:`SnapshotError` saying what is missing or went wrong (no Vulkan driver, the viewer
    exited, timeout, a single-colour image, a picture that never settled),
    :class:`RecordingNotFoundError` for a bad path.
    """
    if width < 64 or height < 64:
        raise ValueError(f"screenshot size must be at least 64x64, got {width}x{height}")
    if timeout_s <= 0:
        raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
    rrd = resolve_recording(rrd).resolve()
    png = Path(png)
    exe = rerun_executable()
    deadline = time.monotonic() + timeout_s
    data: bytes | None = None
    with _exit_on_hangup():
        for attempt in range(3):  # a free port can be taken by someone else before the viewer binds it
            port = free_port()
            with tempfile.TemporaryFile() as output:
                args = [exe, "--headless", "--bind", LOOPBACK, "--port", port]
                args += ["--window-size", f"{width}x{height}", "--hide-welcome-screen"]
                with _Viewer(args, output) as viewer:
                    timed_out = threading.Event()

                    def _expire(v: _Viewer = viewer, flag: threading.Event = timed_out) -> None:
                        flag.set()
                        v.signal_group(getattr(signal, "SIGKILL", signal.SIGTERM))

                    watchdog = threading.Timer(max(0.0, deadline - time.monotonic()), _expire)
                    watchdog.daemon = True
                    watchdog.start()
                    try:
                        data = _screenshot(viewer, port, rrd, width, height, deadline)
                    except SnapshotError:
                        raise
                    except Exception as exc:  # the client's errors: ConnectionError, RuntimeError, ...
                        if timed_out.is_set():
                            raise SnapshotError(
                                f"no screenshot of {rrd} within {timeout_s:g} s (the viewer was killed); "
                                f"a long recording on a software renderer may need a larger timeout"
                            ) from exc
                        failure = _viewer_failure(viewer, output)
                        if failure == "port":
                            if attempt < 2:
                                continue
                            failure = f"the headless viewer could not bind a port on {LOOPBACK} (three tries)"
                        raise SnapshotError(
                            f"the headless viewer failed while rendering {rrd}: {exc}" if failure is None else failure
                        ) from exc
                    finally:
                        watchdog.cancel()
            break
    assert data is not None
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name(png.name + ".part")
    tmp.write_bytes(data)
    tmp.replace(png)
    return png


def _viewer_failure(viewer: _Viewer, output: IO[bytes]) -> str | None:
    """Why the headless viewer stopped answering, from its exit and its output: a message, ``"port"``
    when the port was taken (try another), or None if it is still running (then the caller's error says)."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        viewer.popen.wait(timeout=1.0)  # a panicking viewer takes a moment to exit
    if viewer.running():
        return None
    tail = _tail(output)
    lowered = tail.lower()
    if "address already in use" in lowered or "addrinuse" in lowered:
        return "port"
    code = viewer.popen.returncode
    if any(s in lowered for s in _GRAPHICS_FAILURES):
        return f"{VULKAN_HINT}. The viewer exited with code {code}:\n{tail}"
    return f"Rerun's headless viewer exited with code {code}:\n{tail}"


def _connect(viewer: _Viewer, url: str, deadline: float) -> Any:
    """A ViewerClient connected to the viewer at ``url``, retried while it starts."""
    import rerun as rr

    while True:
        try:
            return rr.experimental.ViewerClient(url)
        except ConnectionError:
            if not viewer.running():
                raise
            if time.monotonic() > deadline:
                raise SnapshotError(f"the headless viewer (pid {viewer.pid}) never answered at {url}") from None
            time.sleep(0.1)


def _screenshot(viewer: _Viewer, port: int, rrd: Path, width: int, height: int, deadline: float) -> bytes:
    """Drive a started headless viewer: open, wait for the load and the layout, go to the end, capture."""
    client = _connect(viewer, f"rerun+http://{LOOPBACK}:{port}/proxy", deadline)
    opened = client.open(str(rrd))
    recording = _wait_loaded(client, set(opened.store_ids), rrd, deadline)
    _go_to_end(client, recording, deadline)
    return _settled_screenshot(client, rrd, width, height, deadline)


def _settled_screenshot(client: Any, rrd: Path, width: int, height: int, deadline: float) -> bytes:
    """The first screenshot that is not single-coloured and equals the one taken just before it.

    A view still waiting for chunks draws a spinner, which moves from frame to frame; a settled
    viewer paused at one time draws the same pixels every frame."""
    last_error = "the viewer rendered a single-colour image (nothing drawn)"
    previous: bytes | None = None
    while True:
        data: bytes = client.take_screenshot(max_size=max(width, height))
        if not data:
            last_error = "the viewer returned an empty screenshot"
            previous = None
        elif png_size(data) != (width, height):
            raise SnapshotError(f"the viewer rendered {png_size(data)} pixels instead of {(width, height)}")
        elif png_is_single_colour(data):
            previous = None
        else:
            pixels = png_pixels(data)
            if pixels == previous:
                return data
            previous = pixels
            last_error = "the picture never settled (the viewer kept drawing something new, e.g. a loading spinner)"
        if time.monotonic() + SETTLE_POLL_S + 1.0 > deadline:
            raise SnapshotError(f"{last_error} for {rrd}")
        time.sleep(SETTLE_POLL_S)


def _wait_loaded(client: Any, store_ids: set[str], rrd: Path, deadline: float) -> Any:
    """Poll the viewer until ``rrd`` is its active recording, nothing is loading, views are laid out,
    and two consecutive polls agree (data no longer arriving). Returns the viewer's Recording."""
    previous: tuple[Any, ...] | None = None
    why = "nothing polled yet"
    while True:
        state = client.get_state()
        recording = next((r for r in state.recordings if r.store_id == state.active_recording), None)
        if recording is None or (store_ids and recording.store_id not in store_ids):
            why = "the recording is not the viewer's active recording"
        elif state.loading:
            why = f"still loading {state.loading}"
        elif not state.views:
            why = "no views laid out (the default blueprint was not applied)"
        else:
            key = (
                recording.store_id,
                tuple((t.name, t.start, t.end) for t in recording.timelines),
                tuple(sorted(v.view_id for v in state.views)),
            )
            if key == previous:
                for v in state.views:
                    if v.reports:
                        log.info("view %r reports %s", v.name, v.reports)
                return recording
            previous = key
            why = "data still arriving"
        if time.monotonic() + POLL_S > deadline:
            raise SnapshotError(f"{rrd} did not finish loading in the headless viewer: {why}")
        time.sleep(POLL_S)


def _go_to_end(client: Any, recording: Any, deadline: float) -> None:
    """Pause the viewer at the end of the recording's sim_time (trails show the whole history), or of
    its current timeline when it has no sim_time."""
    import numpy as np

    timelines = {t.name: t for t in recording.timelines}
    if not timelines:
        return  # static data only: there is no time to move
    timeline = (
        timelines.get(PREFERRED_TIMELINE) or timelines.get(recording.current_timeline) or next(iter(timelines.values()))
    )
    end = int(timeline.end)
    if timeline.time_type == "duration":
        client.set_time(timeline.name, duration=np.timedelta64(end, "ns"), play_state="paused")
    elif timeline.time_type == "timestamp":
        client.set_time(timeline.name, timestamp=np.datetime64(end, "ns"), play_state="paused")
    else:
        client.set_time(timeline.name, sequence=end, play_state="paused")
    while time.monotonic() + POLL_S < deadline:  # the cursor moves on the viewer's next frame
        state = client.get_state()
        current = next((r for r in state.recordings if r.store_id == recording.store_id), None)
        if current is None or (current.current_timeline == timeline.name and current.current_time == end):
            return
        time.sleep(POLL_S / 2)
