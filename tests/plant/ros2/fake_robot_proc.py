"""Start and end a ``formation ros2-fake-robot`` process for the live tests (by pid, whatever happens)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.procs import REPO, free_port


class FakeRobotProc:
    """The fake robot as a subprocess listening on its own loopback port; ``endpoint`` to connect to."""

    def __init__(self, tmp: Path, *args: str, ready_timeout_s: float = 20.0):
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.diag_path = tmp / "fake-robot-diag.json"
        cmd = [sys.executable, "-m", "formation.tools.cli.commands.ros2", "ros2-fake-robot",
               "--listen", self.endpoint, "--diag", str(self.diag_path), *args]  # fmt: skip
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ready_lines: list[str] = []
        robots = args[args.index("--robots") + 1].split(",")
        deadline = time.monotonic() + ready_timeout_s
        while len(self.ready_lines) < len(robots):
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"fake robot exited early: {self.proc.stderr.read()}")
            if "ready" in line:
                self.ready_lines.append(line.strip())
            if time.monotonic() > deadline:
                self.end()
                raise RuntimeError("fake robot not ready in time")

    def diag(self) -> dict:
        return json.loads(self.diag_path.read_text())

    def end(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> tuple[int, str]:
        """Signal the process by pid and wait; SIGKILL if it does not exit. Returns (rc, stderr)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        err = self.proc.stderr.read() if self.proc.stderr else ""
        return self.proc.returncode, err
