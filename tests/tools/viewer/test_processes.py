"""formation.tools.viewer.processes: paths, the native and web viewers, the live server; and that no
rerun process outlives a call."""

from __future__ import annotations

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

from formation.tools.viewer import processes
from formation.tools.viewer.processes import LiveServer, RecordingNotFoundError, free_port, resolve_recording
from tests.tools.viewer._helpers import assert_all_ended, make_run_dir, track_started

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return make_run_dir(tmp_path_factory.mktemp("run"))


@pytest.fixture
def started(monkeypatch) -> list[int]:
    return track_started(monkeypatch)


def test_resolve_recording(run_dir, tmp_path):
    assert resolve_recording(run_dir) == run_dir / "recording.rrd"
    assert resolve_recording(run_dir / "recording.rrd") == run_dir / "recording.rrd"
    with pytest.raises(RecordingNotFoundError, match="without recording.rrd"):
        resolve_recording(tmp_path)
    with pytest.raises(FileNotFoundError, match="no recording at"):
        resolve_recording(tmp_path / "missing.rrd")


def test_a_viewer_is_ended_with_its_whole_group(started):
    """The venv's rerun is a shim running the binary as its child: stop() ends both."""
    with processes._Viewer([processes.rerun_executable(), "--version"]) as viewer:
        pass
    assert viewer.popen.returncode is not None
    assert started == [viewer.pid]
    assert_all_ended(started)


def test_view_without_display_suggests_web(run_dir, monkeypatch, capsys, started):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert processes.view(run_dir) == 2
    assert "--web" in capsys.readouterr().err
    assert not started  # no native viewer is tried without a display


def test_view_web_serves_on_loopback_and_ends_its_child(run_dir):
    code = (
        "import sys; from pathlib import Path; from formation.tools.viewer.processes import view; "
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
        assert proc.wait(timeout=60) == 0  # generous: ending the viewer takes seconds on a loaded machine
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    _gone, alive = psutil.wait_procs(children, timeout=5)
    alive = [p for p in alive if processes._is_alive(p)]
    assert not alive, f"rerun processes left running: {[p.pid for p in alive]}"
    assert_all_ended(sorted(groups))


def test_live_server_serves_on_loopback_and_leaves_nothing_behind():
    server = LiveServer(free_port())
    try:
        assert server.web_url.startswith("http://127.0.0.1:")
        assert server.grpc_url == f"rerun+http://127.0.0.1:{server.grpc_port}/proxy"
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


def test_every_viewer_failure_is_a_viewer_error():
    """A ViewerError is a RunFailed (one line, exit 1); snapshot's and verify's failures are ViewerErrors."""
    from formation.errors import RunFailed
    from formation.tools.viewer import ViewerError, snapshot, verify

    assert issubclass(snapshot.SnapshotError, ViewerError) and issubclass(verify.VerifyError, ViewerError)
    assert issubclass(processes.RecordingNotFoundError, ViewerError)
    assert issubclass(ViewerError, RunFailed) and ViewerError.exit_code == 1
