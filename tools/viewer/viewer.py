"""Look at a recording (a ``.rrd`` file written by the recorder, or a run directory holding
``recording.rrd``): render a PNG on a headless machine, open a viewer for a person, or check the file.

- :func:`snapshot` starts Rerun's headless viewer (``rerun --headless``) on a free port of 127.0.0.1,
  opens the recording through :class:`rerun.experimental.ViewerClient`, waits until it is loaded and
  its default blueprint laid out, moves the time cursor to the end (so the trails show the whole run)
  and saves a screenshot. It needs a Vulkan driver: on a machine without a GPU, the Debian package
  ``mesa-vulkan-drivers`` (lavapipe, a software rasteriser).
- :func:`view` opens the native viewer (``rerun FILE``) when there is a display, or with ``web=True``
  serves Rerun's web viewer on 127.0.0.1 and prints the URL to open, until Ctrl-C.
- :func:`verify` runs ``rerun rrd verify``.

Every viewer is started from the ``rerun`` executable next to ``sys.executable`` (the venv's bin), never
``python -m rerun``. That executable is itself a small Python shim that runs the real binary as its child,
so each viewer is started in a session (and process group) of its own, led by the pid we started, and is
ended through that group: the shim and the binary together, never by name. ``ViewerClient.spawn`` is not
used because it makes the viewer listen on 0.0.0.0 (rerun 0.41); here everything binds 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

log = logging.getLogger(__name__)

RECORDING_FILE = "recording.rrd"  # the recording's name inside a run directory
LOOPBACK = "127.0.0.1"
VULKAN_HINT = (
    "Rerun's headless viewer needs Vulkan: install the Debian package mesa-vulkan-drivers "
    "(software Vulkan, no GPU needed; `sudo apt-get install mesa-vulkan-drivers`) or a GPU driver with Vulkan"
)
_GRAPHICS_FAILURES = ("render context", "graphics adapter", "no suitable adapter", "vulkan", "wgpu")
POLL_S = 0.25  # how often the viewer's state is polled while it loads
STOP_TIMEOUT_S = 5.0  # SIGTERM, then SIGKILL after this long
WEB_READY_TIMEOUT_S = 30.0  # the web viewer must answer HTTP within this long


class ViewerError(Exception):
    """A recording could not be shown, rendered or checked; the message says why."""


class SnapshotError(ViewerError):
    """The headless viewer could not render a screenshot (missing Vulkan, timeout, blank image, ...)."""


class VerifyError(ViewerError):
    """``rerun rrd verify`` rejected a file; the message holds its output."""


class RecordingNotFoundError(ViewerError, FileNotFoundError):
    """Neither a ``.rrd`` file nor a run directory with ``recording.rrd``."""


# --- paths, ports, processes ------------------------------------------------------------------


def resolve_recording(target: Path) -> Path:
    """``target`` itself if it is a file, ``target/recording.rrd`` if it is a run directory."""
    target = Path(target)
    if target.is_dir():
        rrd = target / RECORDING_FILE
        if not rrd.is_file():
            raise RecordingNotFoundError(f"{target} is a directory without {RECORDING_FILE}")
        return rrd
    if not target.is_file():
        raise RecordingNotFoundError(f"no recording at {target} (give a .rrd file or a run directory)")
    return target


def rerun_executable() -> Path:
    """The ``rerun`` CLI installed next to the running interpreter (the venv's bin) by rerun-sdk."""
    exe = Path(sys.executable).with_name("rerun.exe" if os.name == "nt" else "rerun")
    if not exe.is_file():
        raise ViewerError(f"the rerun executable is missing: expected {exe} (install rerun-sdk in this environment)")
    return exe


def free_port() -> int:
    """A TCP port that is free on 127.0.0.1 right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["RERUN_APP_ONLY"] = "true"  # what rerun's own spawn() sets: no analytics opt-in prompt etc.
    env.setdefault("RUST_LOG", "warn")  # rerun logs every load at INFO; keep the terminal readable
    return env


class _Viewer:
    """A rerun process we started, in a session of its own (led by our pid) so that it can be ended as
    a whole: the venv's ``rerun`` shim and the binary it runs as its child. Context manager: always stops."""

    def __init__(self, args: Sequence[str | Path], output: IO[bytes] | None = None) -> None:
        self.args = [str(a) for a in args]
        self.popen = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=output,
            stderr=subprocess.STDOUT if output is not None else None,
            start_new_session=True,
            env=_child_env(),
        )
        self.pid = self.popen.pid
        log.debug("started rerun pid %d: %s", self.pid, " ".join(self.args))

    def __enter__(self) -> _Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def running(self) -> bool:
        return self.popen.poll() is None

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to the viewer's process group (its pgid is our child's pid)."""
        if os.name != "posix":
            with contextlib.suppress(OSError):
                self.popen.kill() if sig == getattr(signal, "SIGKILL", None) else self.popen.terminate()
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, sig)

    def _descendants(self) -> list[Any]:
        import psutil  # a dependency of rerun-sdk

        try:
            return psutil.Process(self.pid).children(recursive=True)
        except psutil.Error:
            return []

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> int | None:
        """End the viewer (SIGTERM, then SIGKILL after ``timeout_s``) and wait for it; idempotent.
        Returns the exit code of the process we started."""
        with _no_interrupt():  # a second Ctrl-C must not leave the viewer running
            return self._stop(timeout_s)

    def _stop(self, timeout_s: float) -> int | None:
        import psutil

        descendants = self._descendants()  # before signalling, while parentage is intact
        self.signal_group(signal.SIGTERM)
        try:
            self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.signal_group(getattr(signal, "SIGKILL", signal.SIGTERM))
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(timeout=timeout_s)
        _gone, alive = psutil.wait_procs(descendants, timeout=timeout_s)
        alive = [p for p in alive if _is_alive(p)]
        for p in alive:
            with contextlib.suppress(psutil.Error):
                p.kill()
        if alive:
            psutil.wait_procs(alive, timeout=timeout_s)
        return self.popen.returncode


def _is_alive(proc: Any) -> bool:
    """True if a psutil process still runs (a zombie waiting for its new parent to reap it does not)."""
    import psutil

    try:
        return proc.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


@contextlib.contextmanager
def _no_interrupt() -> Iterator[None]:
    """Ignore SIGINT (Ctrl-C) for the duration, when in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.default_int_handler)


@contextlib.contextmanager
def _exit_on_hangup() -> Iterator[None]:
    """Turn SIGTERM and SIGHUP into SystemExit while a viewer runs, so ``finally`` blocks end it.

    Our viewers live in sessions of their own (so they can be ended as a whole), which also means a
    closed terminal or a ``kill`` of this process would not reach them. Only possible in the main thread."""
    if threading.current_thread() is not threading.main_thread() or os.name != "posix":
        yield
        return

    def _raise(signum: int, _frame: object) -> None:
        raise SystemExit(128 + signum)

    previous = {s: signal.signal(s, _raise) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _tail(output: IO[bytes], limit: int = 2500) -> str:
    """The last ``limit`` characters a viewer wrote to ``output``, ANSI colours removed."""
    import re

    output.flush()
    output.seek(0)
    text = output.read().decode("utf-8", "replace")
    text = re.sub(r"\x1b\[[0-9;]*m", "", text)
    lines = [
        ln
        for ln in text.splitlines()
        if ln.strip() and "XDG_RUNTIME_DIR" not in ln and not re.match(r"\s+(\d+: |at )|stack backtrace:", ln)
    ]
    return "\n".join(lines)[-limit:]


# --- PNG checks ---------------------------------------------------------------------------------


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PNG, read from its header."""
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise ValueError("not a PNG image")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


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
    blueprint and the time cursor at the end of its timeline. Works without a display (Rerun's headless
    viewer on 127.0.0.1, software Vulkan is enough). The viewer is ended on every exit path, and killed
    when ``timeout_s`` (s, for the whole call) runs out. Returns ``png``.

    Raises :class:`SnapshotError` saying what is missing or went wrong (no Vulkan driver, the viewer
    exited, timeout, a single-colour image), :class:`RecordingNotFoundError` for a bad path.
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
    last_error = "the viewer rendered a single-colour image (nothing drawn)"
    while True:
        data: bytes = client.take_screenshot(max_size=max(width, height))
        if not data:
            last_error = "the viewer returned an empty screenshot"
        elif png_size(data) != (width, height):
            raise SnapshotError(f"the viewer rendered {png_size(data)} pixels instead of {(width, height)}")
        elif not png_is_single_colour(data):
            return data
        if time.monotonic() + 1.0 > deadline:
            raise SnapshotError(f"{last_error} for {rrd}")
        time.sleep(0.5)  # a frame may still be on its way; try again while time is left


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
    """Pause the viewer at the end of the recording's current timeline (trails show the whole history)."""
    import numpy as np

    timelines = {t.name: t for t in recording.timelines}
    if not timelines:
        return  # static data only: there is no time to move
    timeline = timelines.get(recording.current_timeline) or next(iter(timelines.values()))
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
        if current is None or current.current_time == end:
            return
        time.sleep(POLL_S / 2)


# --- view --------------------------------------------------------------------------------------


def has_display() -> bool:
    """True if a native window can be opened ($DISPLAY or $WAYLAND_DISPLAY set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def web_viewer_url(http_port: int, grpc_port: int) -> str:
    """The address of Rerun's web viewer on ``http_port``, showing the gRPC server on ``grpc_port``."""
    source = urllib.parse.quote(f"rerun+http://{LOOPBACK}:{grpc_port}/proxy", safe="")
    return f"http://{LOOPBACK}:{http_port}/?url={source}"


class LiveServer:
    """Rerun's gRPC server and web viewer on 127.0.0.1, for a recording that is still being written.

    ``grpc_url`` is where a recorder connects; ``web_url`` what a person opens. :meth:`stop` ends the
    server's whole process group (it is started in a session of its own).
    """

    def __init__(self, grpc_port: int, web_port: int | None = None) -> None:
        self.grpc_port = int(grpc_port)
        self.web_port = int(web_port) if web_port is not None else free_port()
        self._output = tempfile.TemporaryFile()
        args = [
            rerun_executable(),
            "--serve-web",
            "--bind",
            LOOPBACK,
            "--port",
            self.grpc_port,
            "--web-viewer-port",
            self.web_port,
        ]
        self._viewer = _Viewer(args, self._output)
        if not _wait_http(self._viewer, f"http://{LOOPBACK}:{self.web_port}/", WEB_READY_TIMEOUT_S):
            why = "exited" if not self._viewer.running() else f"did not answer within {WEB_READY_TIMEOUT_S:g} s"
            tail = _tail(self._output)
            self.stop()
            raise ViewerError(f"Rerun's live web viewer on 127.0.0.1:{self.web_port} {why}:\n{tail}")
        self.grpc_url = f"rerun+http://{LOOPBACK}:{self.grpc_port}/proxy"
        self.web_url = web_viewer_url(self.web_port, self.grpc_port)

    def stop(self) -> None:
        self._viewer.stop()
        self._output.close()


def view(target: Path, web: bool = False, port: int | None = None) -> int:
    """Open the recording ``target`` (a ``.rrd`` file or a run directory) for a person; returns an exit code.

    ``web=True``: serve Rerun's web viewer on 127.0.0.1 (HTTP on ``port``, a free one by default, plus a
    gRPC port for the data), print the URL to open and run until Ctrl-C. Otherwise start the native viewer
    and wait for its window to close (``port``: its gRPC server's port); without a display say so and
    suggest ``--web`` instead (a native viewer without one fails after ~11 s).
    """
    rrd = resolve_recording(target).resolve()
    exe = rerun_executable()
    if web:
        return _serve_web(exe, rrd, port)
    if not has_display():
        print(
            "formation view: no display ($DISPLAY and $WAYLAND_DISPLAY are unset), so no native viewer.\n"
            f"  formation view {target} --web     serves the web viewer on 127.0.0.1 (open it in a browser, "
            "or through `ssh -L` from another machine)\n"
            f"  formation snapshot {target} --png FILE     renders a PNG without a display",
            file=sys.stderr,
        )
        return 2
    args = [exe, "--bind", LOOPBACK, "--port", port or free_port(), rrd]
    with _exit_on_hangup(), _Viewer(args) as viewer:
        print(f"Rerun viewer (pid {viewer.pid}) showing {rrd}; close its window or press Ctrl-C to stop.", flush=True)
        try:
            return viewer.popen.wait()
        except KeyboardInterrupt:
            return 130


def _serve_web(exe: Path, rrd: Path, port: int | None) -> int:
    """``rerun --serve-web`` on 127.0.0.1 (no browser is opened: the URL is printed), until Ctrl-C."""
    http_port = int(port) if port is not None else free_port()
    grpc_port = free_port()
    while grpc_port == http_port:
        grpc_port = free_port()
    # The server buffers the file for each viewer that connects; give it room for the whole recording.
    memory_mib = max(1024, 2 * rrd.stat().st_size // 2**20)
    args = [exe, "--serve-web", "--bind", LOOPBACK, "--port", grpc_port, "--web-viewer-port", http_port]
    args += ["--server-memory-limit", f"{memory_mib}MiB", rrd]
    url = web_viewer_url(http_port, grpc_port)
    with _exit_on_hangup(), tempfile.TemporaryFile() as output, _Viewer(args, output) as viewer:
        try:
            if not _wait_http(viewer, f"http://{LOOPBACK}:{http_port}/", WEB_READY_TIMEOUT_S):
                why = "exited" if not viewer.running() else f"did not answer within {WEB_READY_TIMEOUT_S:g} s"
                print(f"formation view: Rerun's web viewer {why}:\n{_tail(output)}", file=sys.stderr)
                return 1
            print(
                f"Rerun web viewer for {rrd} (rerun pid {viewer.pid}), open:\n  {url}\n"
                f"It listens on 127.0.0.1 only; from another machine: "
                f"ssh -L {http_port}:127.0.0.1:{http_port} -L {grpc_port}:127.0.0.1:{grpc_port} HOST\n"
                "Ctrl-C to stop.",
                flush=True,
            )
            code = viewer.popen.wait()
            print(f"formation view: the web viewer exited with code {code}:\n{_tail(output)}", file=sys.stderr)
            return code or 1
        except KeyboardInterrupt:
            return 0


def _wait_http(viewer: _Viewer, url: str, timeout_s: float) -> bool:
    """True once ``url`` answers HTTP, False if the viewer exits or ``timeout_s`` passes first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and viewer.running():
        try:
            with urllib.request.urlopen(url, timeout=2.0) as response:
                if response.status < 500:
                    return True
        except (urllib.error.URLError, OSError):
            pass
        time.sleep(0.1)
    return False


# --- verify ------------------------------------------------------------------------------------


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
