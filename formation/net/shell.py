"""What every networked process shares: signals, the Zenoh session, the inbox, the start barrier.

A process (plant, agent, leader, monitor) is a thin shell around a core object: Zenoh callbacks
validate messages and hand them to an :class:`~formation.net.inbox.Inbox`; the process's single
main thread drains the inbox and runs the core. SIGINT and SIGTERM set a stop flag that every loop
checks, so a process always leaves its ``with ProcessShell(...)`` block: it flushes what it records
and closes its session (an open Zenoh session hangs the interpreter's exit).

Start barrier: each process declares its subscriptions, then a liveliness token, then waits for
the launcher's ``start`` message. The message lists every role of the run; a process begins only
when it has seen all their tokens on its own session, which guarantees it knows their
subscriptions (declarations travel in order on a link), so nothing it publishes is lost.

Loss of the team: a process whose run lists the launcher (contract version 2) stops when the
launcher's liveliness token ``alive/launcher`` vanishes after it was seen, and, when started with
``--parent-pipe`` (the launcher does so), when its standard input reaches end of file: the launcher
holds the other end, so a launcher killed with SIGKILL leaves no process running. ``launcher_lost``
then says why; the plant brakes its robots to rest on it.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import BadInput, LockstepTimeout
from ..options import ProcessOptions
from ..scenario import Scenario
from .admission import Admission
from .bus import Bus
from .inbox import Arrival, Inbox, Kind
from .wire import Envelope

__all__ = [
    "Arrival",
    "Inbox",
    "Kind",
    "LockstepTimeout",
    "ProcessShell",
    "StartInfo",
    "role_file",
    "setup_logging",
]

log = logging.getLogger("formation.net.shell")

START_TIMEOUT_S = 60.0


@dataclass
class StartInfo:
    """The ``start`` message: version 2 adds the run's duration and rates (None from version 1)."""

    t0_wall_s: float  # wall-clock instant (epoch s) of step 0 in wall mode
    clock: str
    roles: list[str]
    duration_s: float | None = None
    physics_hz: int | None = None
    sensor_hz: int | None = None
    control_hz: int | None = None

    @classmethod
    def from_fields(cls, fields: dict[str, Any]) -> StartInfo:
        return cls(
            fields["t0_wall_s"],
            fields["clock"],
            list(fields["roles"]),
            fields.get("duration_s"),
            fields.get("physics_hz"),
            fields.get("sensor_hz"),
            fields.get("control_hz"),
        )


class ProcessShell:
    """Scenario, signals, bus and start barrier of one process with role ``role`` (e.g. ``agent/3``).

    A context manager: ``with ProcessShell(role, options) as shell:`` closes the session on every
    exit. ``scenario`` (default: ``options.scenario.load()``) is read before any session opens, so a
    bad scenario is rejected before the process is visible to the others.
    """

    def __init__(self, role: str, options: ProcessOptions, scenario: Scenario | None = None):
        self.role = role
        self.options = options
        self.scenario: Scenario = scenario if scenario is not None else options.scenario.load()
        self.clock = options.clock
        self.inbox = Inbox()
        self.stop_reason: str | None = None
        self.launcher_lost: str | None = None  # why the launcher is known to be gone (None: it is not)
        self._launcher_seen = False
        self._start: StartInfo | None = None
        self._alive: set[str] = set()
        self._alive_cond = threading.Condition()
        # kept after close(): a SIGINT of the teardown that comes while files are written only sets the flag
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        self.bus = Bus(role, options.namespace, options.zenoh.config(role, options.namespace, self.scenario))
        self.bus.admission = Admission(self.scenario, self.clock, role)  # every receiver's plausibility checks
        self.bus.subscribe(self.bus.keys.start, "start", self._on_start)
        self.bus.subscribe(self.bus.keys.stop, "stop", self._on_stop)
        self.bus.watch_alive(self._on_alive)
        if options.parent_pipe:
            threading.Thread(target=self._watch_parent_pipe, name="parent-pipe", daemon=True).start()

    def __enter__(self) -> ProcessShell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ signals and control
    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.request_stop(signal.Signals(signum).name)

    def request_stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
        self.inbox.stop()
        with self._alive_cond:
            self._alive_cond.notify_all()

    @property
    def stopping(self) -> bool:
        return self.stop_reason is not None

    def _on_start(self, env: Envelope, fields: dict[str, Any]) -> None:
        with self._alive_cond:
            self._start = StartInfo.from_fields(fields)
            self.bus.admission.started(fields["t0_wall_s"], fields.get("duration_s"))
            self._alive_cond.notify_all()

    def _on_stop(self, env: Envelope, fields: dict[str, Any]) -> None:
        self.request_stop(f"stop from {env.sender}: {fields['reason']}")

    def _on_alive(self, role: str, alive: bool) -> None:
        with self._alive_cond:
            (self._alive.add if alive else self._alive.discard)(role)
            self._alive_cond.notify_all()
        if role == "launcher":
            if alive:
                self._launcher_seen = True
            elif self._launcher_seen:
                self._lose_launcher("its liveliness token vanished")

    def _watch_parent_pipe(self) -> None:
        """Block on standard input: end of file means the launcher (which holds the pipe) is gone."""
        try:  # the raw descriptor: a buffered reader's lock would block the interpreter's exit
            while os.read(0, 4096):
                pass
        except OSError:
            pass
        self._lose_launcher("its pipe closed")

    def _lose_launcher(self, how: str) -> None:
        if self.launcher_lost is None:
            self.launcher_lost = how
            log.warning("%s: the launcher is gone (%s); stopping", self.role, how)
        self.request_stop(f"the launcher is gone ({how})")

    # ------------------------------------------------------------ start barrier
    def wait_start(self, timeout_s: float = START_TIMEOUT_S) -> StartInfo | None:
        """Declare readiness and block until the run starts (None if stopped).

        Raises LockstepTimeout when the run has not started after ``timeout_s``, and BadInput when it
        started with another clock than this process's.
        """
        self.bus.declare_alive()
        join = self.options.join_t0_wall_s
        if join is not None:  # restarted into a running run (the launcher's restart): no start barrier
            log.info("%s rejoins the run started at %.3f", self.role, join)
            admission = getattr(self.bus, "admission", None)
            if admission is not None:  # the plausibility checks need the run's t0 too
                admission.started(join, None)
            return StartInfo(join, self.clock, [])
        log.info("%s ready, waiting for start", self.role)
        deadline = time.monotonic() + timeout_s
        with self._alive_cond:
            while not self.stopping:
                start = self._start
                if start is not None and set(start.roles) <= self._alive:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(start.roles) - self._alive) if start else ["start message"]
                    raise LockstepTimeout(f"{self.role}: not started after {timeout_s:g} s; missing {missing}")
                self._alive_cond.wait(min(left, 0.5))
        if self.stopping:
            return None
        if start.clock != self.clock:
            raise BadInput(f"{self.role} runs with --clock {self.clock} but the run started with {start.clock}")
        return start

    # ------------------------------------------------------------ files and closing
    def write_json(self, name: str, content: dict[str, Any]) -> Path | None:
        """Write ``content`` to ``OUT/name`` atomically (nothing without an out dir); returns the path."""
        if self.options.out is None:
            return None
        path = Path(self.options.out) / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(content, indent=2, default=float) + "\n")
        tmp.replace(path)
        return path

    def close(self) -> None:
        """Close the session (idempotent)."""
        self.bus.close()


def setup_logging(role: str) -> None:
    logging.basicConfig(
        level=os.environ.get("FORMATION_LOG", "INFO"),
        format=f"%(asctime)s {role} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )


def role_file(role: str) -> str:
    """File-name form of a role: ``agent/3`` -> ``agent-3``."""
    return role.replace("/", "-")
