"""viewer: verify, headless snapshots, the web viewer; and that no rerun process outlives a call."""

from __future__ import annotations

import glob
import io
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import psutil
import pytest
from PIL import Image

from formation import scenario as scenario_mod
from formation.simulation import simulate
from formation.tools.recording.recording import record_run
from formation.tools.viewer import viewer
from formation.tools.viewer.viewer import (
    RecordingNotFoundError,
    SnapshotError,
    VerifyError,
    png_is_single_colour,
    png_size,
    resolve_recording,
    snapshot,
    verify,
)

REPO = Path(__file__).resolve().parents[3]
ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A run directory holding a 2 s recording of paper-100hz."""
    path = tmp_path_factory.mktemp("run")
    record = simulate(scenario_mod.load("paper-100hz").with_overrides(duration_s=2.0))
    record_run(record, path / "recording.rrd")
    return path


def _vulkan_icds() -> list[str]:
    env = [p for var in ("VK_DRIVER_FILES", "VK_ICD_FILENAMES") for p in os.environ.get(var, "").split(os.pathsep)]
    return [p for p in env if p and os.path.exists(p)] + [f for d in ICD_DIRS for f in glob.glob(f"{d}/*.json")]


needs_vulkan = pytest.mark.skipif(
    not _vulkan_icds(),
    reason="no Vulkan driver (no ICD file under /usr/share/vulkan/icd.d): Rerun's headless viewer cannot render; "
    "install the Debian package mesa-vulkan-drivers",
)


def _group_alive(pgid: int) -> list[int]:
    """Pids of live (non-zombie) processes in the process group ``pgid``."""
    alive = []
    for proc in psutil.process_iter(["status"]):
        try:
            if os.getpgid(proc.pid) == pgid and proc.info["status"] != psutil.STATUS_ZOMBIE:
                alive.append(proc.pid)
        except (ProcessLookupError, psutil.Error):
            pass
    return alive


@pytest.fixture
def started(monkeypatch) -> list[int]:
    """Pids of the viewers formation.tools.viewer.viewer starts during a test (each leads its own process group)."""
    pids: list[int] = []
    original = viewer._Viewer.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        pids.append(self.pid)

    monkeypatch.setattr(viewer._Viewer, "__init__", init)
    return pids


def _assert_all_ended(pids: list[int]) -> None:
    for pid in pids:
        assert not _group_alive(pid), f"rerun processes of group {pid} still running: {_group_alive(pid)}"


# --- paths and verify ------------------------------------------------------------------------------


def test_resolve_recording(run_dir, tmp_path):
    assert resolve_recording(run_dir) == run_dir / "recording.rrd"
    assert resolve_recording(run_dir / "recording.rrd") == run_dir / "recording.rrd"
    with pytest.raises(RecordingNotFoundError, match="without recording.rrd"):
        resolve_recording(tmp_path)
    with pytest.raises(FileNotFoundError, match="no recording at"):
        resolve_recording(tmp_path / "missing.rrd")


def test_verify_accepts_a_recording(run_dir):
    verify(run_dir / "recording.rrd")
    verify(run_dir)


def test_verify_rejects_truncated_and_garbage_files(run_dir, tmp_path):
    data = (run_dir / "recording.rrd").read_bytes()
    bad = {
        "truncated.rrd": data[: len(data) // 2],
        "garbage.rrd": bytes(range(256)) * 20,
        "text.rrd": b"not a recording\n",
        "empty.rrd": b"",
    }
    for name, content in bad.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(VerifyError):
            verify(path)


# --- PNG checks ------------------------------------------------------------------------------------


def _png(img: Image.Image) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def test_png_checks():
    blank = _png(Image.new("RGBA", (120, 80), (18, 18, 18, 255)))
    assert png_size(blank) == (120, 80)
    assert png_is_single_colour(blank)
    img = Image.new("RGB", (120, 80), (18, 18, 18))
    img.putpixel((60, 40), (200, 10, 10))
    assert not png_is_single_colour(_png(img))
    with pytest.raises(ValueError):
        png_size(b"GIF89a...")


# --- snapshot --------------------------------------------------------------------------------------


@needs_vulkan
def test_snapshot_renders_the_recording(run_dir, tmp_path, started):
    out = tmp_path / "shots" / "run.png"
    t0 = time.monotonic()
    try:
        assert snapshot(run_dir, out, width=800, height=500, timeout_s=60) == out
    except SnapshotError as exc:
        if viewer.VULKAN_HINT in str(exc):
            pytest.skip(f"Rerun's headless viewer cannot render here: {exc}")
        raise
    elapsed = time.monotonic() - t0
    data = out.read_bytes()
    assert png_size(data) == (800, 500)
    with Image.open(out) as img:
        assert img.size == (800, 500)
        assert img.convert("RGB").getcolors(maxcolors=16) is None, "expected a real picture, not a few flat colours"
    assert elapsed < 60
    assert started and len(started) == 1
    _assert_all_ended(started)


def test_snapshot_without_vulkan_says_what_is_missing(run_dir, tmp_path, monkeypatch, started):
    monkeypatch.setenv("WGPU_BACKEND", "vulkan")  # no fallback to OpenGL
    monkeypatch.setenv("VK_DRIVER_FILES", str(tmp_path / "no-such-icd.json"))
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "no-such-icd.json"))
    with pytest.raises(SnapshotError, match="mesa-vulkan-drivers"):
        snapshot(run_dir, tmp_path / "x.png", timeout_s=30)
    assert not (tmp_path / "x.png").exists()
    _assert_all_ended(started)


@needs_vulkan
def test_snapshot_timeout_kills_the_viewer(run_dir, tmp_path, started):
    with pytest.raises(SnapshotError):
        snapshot(run_dir, tmp_path / "x.png", timeout_s=0.3)
    assert started
    _assert_all_ended(started)


# --- view ------------------------------------------------------------------------------------------


def test_view_without_display_suggests_web(run_dir, monkeypatch, capsys, started):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert viewer.view(run_dir) == 2
    assert "--web" in capsys.readouterr().err
    assert not started  # no native viewer is tried without a display


def test_view_web_serves_on_loopback_and_ends_its_child(run_dir):
    code = (
        "import sys; from pathlib import Path; from formation.tools.viewer.viewer import view; "
        "sys.exit(view(Path(sys.argv[1]), True))"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(run_dir)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 30
        url = None
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            url = next((ln.strip() for ln in list(lines) if ln.strip().startswith("http://")), None)
            time.sleep(0.05)
        assert url, f"no URL printed; stdout {lines}, exit {proc.poll()}"
        assert url.startswith("http://127.0.0.1:")
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children, "the web viewer should run as a child"
        groups = {os.getpgid(c.pid) for c in children}
        assert proc.pid not in groups  # its own group, so it is ended by view(), not by the signal we send
        with urllib.request.urlopen(url, timeout=5) as response:
            assert response.status == 200
            assert b"<html" in response.read(4096).lower()
        listening = [c.laddr for c in psutil.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN]
        ours = [a for a in listening if a.port == int(url.split(":")[2].split("/")[0])]
        assert ours and all(a.ip == "127.0.0.1" for a in ours), f"web viewer listens on {ours}"
        for child in children:
            for conn in child.net_connections(kind="tcp"):
                if conn.status == psutil.CONN_LISTEN:
                    assert conn.laddr.ip == "127.0.0.1", f"rerun listens on {conn.laddr}"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    _gone, alive = psutil.wait_procs(children, timeout=5)
    alive = [p for p in alive if viewer._is_alive(p)]
    assert not alive, f"rerun processes left running: {[p.pid for p in alive]}"
    _assert_all_ended(sorted(groups))


def test_live_server_serves_on_loopback_and_leaves_nothing_behind():
    import urllib.request

    import psutil

    from formation.tools.viewer.viewer import LiveServer, free_port

    server = LiveServer(free_port())
    try:
        assert server.web_url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(f"http://127.0.0.1:{server.web_port}/", timeout=5) as r:
            assert r.status == 200
        pid = server._viewer.pid
        listening = [
            c
            for c in psutil.net_connections("tcp")
            if c.status == "LISTEN" and c.pid is not None and c.laddr.port in (server.web_port, server.grpc_port)
        ]
        assert listening and all(c.laddr.ip == "127.0.0.1" for c in listening)
    finally:
        server.stop()
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
