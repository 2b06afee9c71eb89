"""Helpers of the process-level tests: start ``formation run``, follow its output, find its processes
by the run's namespace and end every one of them by pid, whatever the test's outcome."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import psutil

from formation.net.ports import free_port  # noqa: F401  (the tests import it from here)

REPO = Path(__file__).resolve().parents[1]


def fresh_namespace(tag: str) -> str:
    return f"test-{tag}-{uuid.uuid4().hex[:8]}"


def formation_cmd() -> list[str]:
    """The ``formation`` entry point of this interpreter's environment."""
    script = Path(sys.executable).with_name("formation")
    return [str(script)] if script.exists() else [sys.executable, "-m", "formation.tools.cli.main"]


def processes_of(namespace: str) -> list[psutil.Process]:
    """Live (non-zombie) processes, other than this one, whose command line holds ``namespace``."""
    found = []
    for p in psutil.process_iter(["pid", "cmdline", "status"]):
        if p.pid == os.getpid():
            continue
        cmdline = p.info.get("cmdline") or []
        if namespace in cmdline and p.info.get("status") != psutil.STATUS_ZOMBIE:
            found.append(p)
    return found


def child_with(namespace: str, *args: str) -> psutil.Process | None:
    """The process of ``namespace`` whose command line contains ``args`` in sequence (e.g. --robot 3)."""
    n = len(args)
    for p in processes_of(namespace):
        try:
            cmd = p.cmdline()
        except psutil.Error:
            continue
        if "formation.tools.cli.main" not in cmd:  # the launcher itself runs the formation script
            continue
        if any(tuple(cmd[i : i + n]) == args for i in range(len(cmd) - n + 1)):
            return p
    return None


def alive(procs: Iterable[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def kill_all(procs: Iterable[psutil.Process], timeout: float = 5.0) -> None:
    """SIGKILL each still-running process by its pid and wait for it."""
    procs = alive(procs)
    for p in procs:
        try:
            p.send_signal(signal.SIGKILL)
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(procs, timeout=timeout)


class Reaper:
    """Remembers every process a test caused to exist and kills the survivors by pid at the end."""

    def __init__(self) -> None:
        self.procs: dict[int, psutil.Process] = {}
        self.namespaces: list[str] = []

    def track(self, proc: psutil.Process | int) -> psutil.Process | None:
        """Remember a process (None if the pid is already gone)."""
        try:
            p = proc if isinstance(proc, psutil.Process) else psutil.Process(proc)
        except psutil.NoSuchProcess:
            return None
        return self.procs.setdefault(p.pid, p)

    def track_namespace(self, namespace: str) -> None:
        self.namespaces.append(namespace)

    def scan(self) -> None:
        for ns in self.namespaces:
            for p in processes_of(ns):
                self.track(p)

    def survivors(self) -> list[psutil.Process]:
        self.scan()
        return alive(self.procs.values())

    def cleanup(self) -> None:
        self.scan()
        kill_all(self.procs.values())


class LauncherProcess:
    """``formation run ...`` as a subprocess in its own session, its output collected line by line."""

    def __init__(self, args: list[str], out: Path, namespace: str, reaper: Reaper):
        self.namespace = namespace
        self.out = Path(out)
        self.reaper = reaper
        reaper.track_namespace(namespace)
        argv = [*formation_cmd(), "run", *args, "--namespace", namespace, "--out", str(out)]
        self.popen = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=REPO,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            start_new_session=True,
        )
        self.proc = psutil.Process(self.popen.pid)
        reaper.track(self.proc)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._pump, daemon=True)
        self._reader.start()

    def _pump(self) -> None:
        for raw in self.popen.stdout:
            with self._cond:
                self.lines.append(raw.decode("utf-8", "replace").rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def output(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def wait_for(self, text: str, timeout: float) -> bool:
        """Block until a line containing ``text`` was printed (False on timeout or exit)."""
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                if any(text in line for line in self.lines[seen:]):
                    return True
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.popen.poll() is not None and not self._reader.is_alive()):
                    return False
                self._cond.wait(min(left, 0.2))

    def wait_spawned(self, timeout: float) -> list[psutil.Process]:
        """The children, taken when the launcher says it spawned them (they wait for the start then)."""
        if not self.wait_for("[run] namespace", timeout):
            return []
        # the launcher may still be spawning when it prints the namespace; once the run has started
        # every child has declared itself, so all of them exist
        self.wait_for("[run] started", timeout)
        return self.children()

    def children(self) -> list[psutil.Process]:
        """The launcher's child processes now (tracked for cleanup)."""
        try:
            kids = self.proc.children(recursive=True)
        except psutil.NoSuchProcess:
            kids = []
        for k in kids:
            self.reaper.track(k)
        return kids

    def wait(self, timeout: float) -> int:
        try:
            rc = self.popen.wait(timeout)
        finally:
            self._reader.join(timeout=5.0)
        return rc


def read_json(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())
