"""formation.tools.viewer.snapshot: headless PNGs of recordings, with the Team panel drawn every time."""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from formation.tools.recording import chunk_count
from formation.tools.viewer import processes
from formation.tools.viewer import snapshot as snapshot_mod
from formation.tools.viewer.snapshot import SnapshotError, png_is_single_colour, png_pixels, png_size, snapshot
from tests.tools.viewer._helpers import (
    assert_all_ended,
    make_run_dir,
    make_wall_clock_recording,
    needs_vulkan,
    track_started,
)

RENDERS = 4  # renders of one wall-clock recording: the empty panel came 4 times in 7


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return make_run_dir(tmp_path_factory.mktemp("run"))


@pytest.fixture(scope="module")
def wall_rrd(tmp_path_factory) -> Path:
    return make_wall_clock_recording(tmp_path_factory.mktemp("wall") / "recording.rrd")


@pytest.fixture
def started(monkeypatch) -> list[int]:
    return track_started(monkeypatch)


def _png(img: Image.Image) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def _drawn(data: bytes, x: tuple[float, float], y: tuple[float, float]) -> float:
    """Fraction of the pixels in the region (fractions of the width and height) that differ clearly
    from the region's background (its median colour)."""
    with Image.open(io.BytesIO(data)) as img:
        a = np.asarray(img.convert("RGB")).astype(int)
    h, w, _ = a.shape
    region = a[int(y[0] * h) : int(y[1] * h), int(x[0] * w) : int(x[1] * w)]
    background = np.median(region.reshape(-1, 3), axis=0)
    return float((np.abs(region - background).sum(axis=2) > 60).mean())


# Where the default blueprint puts the Team view (left 3/5 of the window, top 3/4), inside its border and
# clear of its title bar and the spinner's corner; the trails of a 15 s run reach its left eighth.
SCENE = ((0.02, 0.55), (0.10, 0.68))
TRAIL_STRIP = ((0.01, 0.12), (0.10, 0.68))


def _skip_without_render(exc: SnapshotError) -> None:
    if snapshot_mod.VULKAN_HINT in str(exc):
        pytest.skip(f"Rerun's headless viewer cannot render here: {exc}")


# --- PNG checks ------------------------------------------------------------------------------------


def test_png_checks():
    blank = _png(Image.new("RGBA", (120, 80), (18, 18, 18, 255)))
    assert png_size(blank) == (120, 80)
    assert png_is_single_colour(blank)
    img = Image.new("RGB", (120, 80), (18, 18, 18))
    img.putpixel((60, 40), (200, 10, 10))
    assert not png_is_single_colour(_png(img))
    assert png_pixels(_png(img)) != png_pixels(blank)
    assert png_pixels(_png(img)) == png_pixels(_png(img.convert("RGBA")))  # pixels, not the encoding
    with pytest.raises(ValueError):
        png_size(b"GIF89a...")


class _Frames:
    """A viewer client whose screenshots are the given PNGs, one per call (the last one repeats)."""

    def __init__(self, frames: list[bytes]) -> None:
        self.frames = frames
        self.calls = 0

    def take_screenshot(self, max_size: int | None = None) -> bytes:
        frame = self.frames[min(self.calls, len(self.frames) - 1)]
        self.calls += 1
        return frame


def _frame(spinner_phase: int, drawn: bool = True) -> bytes:
    img = Image.new("RGB", (100, 64), (13, 13, 13))
    if drawn:
        img.putpixel((50, 30), (200, 200, 200))
    img.putpixel((90 + spinner_phase, 5), (255, 255, 255))  # the moving dot of a loading spinner
    return _png(img)


def test_a_screenshot_is_taken_only_once_the_picture_has_settled(monkeypatch):
    monkeypatch.setattr(snapshot_mod, "SETTLE_POLL_S", 0.0)
    blank = _png(Image.new("RGB", (100, 64), (13, 13, 13)))
    settled = _frame(0)
    client = _Frames([blank, _frame(1, drawn=False), _frame(2), _frame(3), settled, settled])
    data = snapshot_mod._settled_screenshot(client, Path("x.rrd"), 100, 64, time.monotonic() + 30)
    assert data == settled and client.calls == 6


def test_a_picture_that_never_settles_is_an_error(monkeypatch):
    monkeypatch.setattr(snapshot_mod, "SETTLE_POLL_S", 0.05)
    client = _Frames([_frame(i % 4) for i in range(10_000)])
    with pytest.raises(SnapshotError, match="never settled .*loading spinner.* for x.rrd"):
        snapshot_mod._settled_screenshot(client, Path("x.rrd"), 100, 64, time.monotonic() + 1.2)


# --- snapshots with the headless viewer ------------------------------------------------------------


@needs_vulkan
def test_snapshot_renders_the_recording(run_dir, tmp_path, started):
    out = tmp_path / "shots" / "run.png"
    try:
        assert snapshot(run_dir, out, width=800, height=500, timeout_s=60) == out
    except SnapshotError as exc:
        _skip_without_render(exc)
        raise
    data = out.read_bytes()
    assert png_size(data) == (800, 500)
    with Image.open(out) as img:
        assert img.convert("RGB").getcolors(maxcolors=16) is None, "expected a real picture, not a few flat colours"
    assert _drawn(data, *SCENE) > 0.01, "the Team panel is empty"
    assert started and len(started) == 1
    assert_all_ended(started)


@needs_vulkan
def test_a_wall_clock_recording_opens_on_sim_time(wall_rrd):
    """Before any cursor move: the viewer shows sim_time, the blueprint's timeline, not wall_time."""
    port = processes.free_port()
    args = [processes.rerun_executable(), "--headless", "--bind", processes.LOOPBACK, "--port", port]
    with processes._Viewer([*args, "--hide-welcome-screen"]) as viewer:
        deadline = time.monotonic() + 60
        client = snapshot_mod._connect(viewer, f"rerun+http://127.0.0.1:{port}/proxy", deadline)
        opened = client.open(str(wall_rrd.resolve()))
        recording = snapshot_mod._wait_loaded(client, set(opened.store_ids), wall_rrd, deadline)
    assert {t.name for t in recording.timelines} == {"sim_time", "wall_time"}
    assert recording.current_timeline == "sim_time"


@needs_vulkan
def test_a_wall_clock_recording_draws_the_team_with_trails_every_time(wall_rrd, tmp_path, started):
    assert chunk_count(wall_rrd) > 1000  # the many small chunks of a live recording
    scene, trails = [], []
    for i in range(RENDERS):
        out = tmp_path / f"wall-{i}.png"
        try:
            snapshot(wall_rrd, out, width=960, height=540, timeout_s=90)  # small: ~4 s a render
        except SnapshotError as exc:
            _skip_without_render(exc)
            raise
        data = out.read_bytes()
        scene.append(_drawn(data, *SCENE))
        trails.append(_drawn(data, *TRAIL_STRIP))
    # drawn: about 3 % of the Team region (robots, links, trails); empty with a spinner: 0
    assert all(f > 0.01 for f in scene), f"Team panel drawn fraction per render: {scene}"
    # sim_time with its (-inf, cursor] range on the trails: they reach the left of the panel
    assert all(f > 0.003 for f in trails), f"trail strip drawn fraction per render: {trails}"
    assert len(started) == RENDERS
    assert_all_ended(started)


def test_snapshot_without_vulkan_says_what_is_missing(run_dir, tmp_path, monkeypatch, started):
    monkeypatch.setenv("WGPU_BACKEND", "vulkan")  # no fallback to OpenGL
    monkeypatch.setenv("VK_DRIVER_FILES", str(tmp_path / "no-such-icd.json"))
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "no-such-icd.json"))
    with pytest.raises(SnapshotError, match="mesa-vulkan-drivers"):
        snapshot(run_dir, tmp_path / "x.png", timeout_s=30)
    assert not (tmp_path / "x.png").exists()
    assert_all_ended(started)


@needs_vulkan
def test_snapshot_timeout_kills_the_viewer(run_dir, tmp_path, started):
    with pytest.raises(SnapshotError):
        snapshot(run_dir, tmp_path / "x.png", timeout_s=0.3)
    assert started
    assert_all_ended(started)
