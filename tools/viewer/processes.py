"""Rerun processes we start and end: the native viewer and the web viewer for a person
(:func:`view`), the live web viewer of a running team (:class:`LiveServer`), and the helpers the
headless snapshot uses (:class:`_Viewer`, :func:`free_port`, ...).

Every viewer is started from the ``rerun`` executable next to ``sys.executable`` (the venv's bin), never
``python -m rerun``. That executable is itself a small Python shim that runs the real binary as its child,
so each viewer is started in a session (and process group) of its own, led by the pid we started, and is
ended through that group: the shim and the binary together, never by name. ``ViewerClient.spawn`` is not
used because it makes the viewer listen on 0.0.0.0 (rerun 0.41); here everything binds 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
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

from formation.errors import RunFailed
from formation.net.ports import LOOPBACK, free_port

log = logging.getLogger(__name__)

RECORDING_FILE = "recording.rrd"  # the recording's name inside a run directory
STOP_TIMEOUT_S = 5.0  # SIGTERM, then SIGKILL after this long
WEB_READY_TIMEOUT_S = 30.0  # the web viewer must answer HTTP within this long


class ViewerError(RunFailed):
    """A recording could not be shown, rendered or checked; the message says why (exit code 1)."""


class RecordingNotFoundError(ViewerError, FileNotFoundError):
    """Neither a ``.rrd`` file nor a run directory with ``recording.rrd``."""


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
    """Turn SIGTERM and SIGHUP into KeyboardInterrupt while a viewer runs, so ``finally`` blocks end it
    (the command line reports it as an interruption, exit 130).

    Our viewers live in sessions of their own (so they can be ended as a whole), which also means a
    closed terminal or a ``kill`` of this process would not reach them. Only possible in the main thread."""
    if threading.current_thread() is not threading.main_thread() or os.name != "posix":
        yield
        return

    def _raise(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = {s: signal.signal(s, _raise) for s in (signal.SIGTERM, signal.SIGHUP)}
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        # started in the background by a shell without job control, SIGINT comes ignored and Python
        # then installs no KeyboardInterrupt for it: Ctrl-C (or a supervisor's SIGINT) must still stop us
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _raise)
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
