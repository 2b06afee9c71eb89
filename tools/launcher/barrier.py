"""The start barrier: wait until every role's liveliness token is up, then publish ``start``.

:class:`RoleWatch` is used by the launcher (``formation run``) and by ``formation start`` (the
barrier alone, for processes started by hand).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from formation.errors import EXIT_OK, RunFailed
from formation.net.bus import Bus
from formation.options import StartOptions

START_DELAY_S = 1.0  # wall clock: t0 this far after the start message, so every process is waiting
READY_TIMEOUT_S = 60.0


class RoleWatch:
    """The roles whose liveliness tokens a session sees: the start barrier of a run."""

    def __init__(self, bus: Bus):
        self.alive: set[str] = set()
        self._cond = threading.Condition()
        bus.watch_alive(self._on_change)

    def _on_change(self, role: str, up: bool) -> None:
        with self._cond:
            (self.alive.add if up else self.alive.discard)(role)
            self._cond.notify_all()

    def wait(self, roles: set[str], timeout_s: float, abort: Callable[[], bool] | None = None) -> set[str]:
        """Block until every role is up; returns the roles still missing (empty: all up). ``abort()``
        is polled every 0.1 s and ends the wait early when it returns True."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not roles <= self.alive:
                if (abort is not None and abort()) or time.monotonic() > deadline:
                    break
                self._cond.wait(0.1)
            return set(roles) - self.alive


def start_run(options: StartOptions) -> int:
    """``formation start``: for processes started by hand, wait for their tokens and start the run.

    The same barrier as the launcher's without spawning anything: the run starts once every role
    in ``options.roles`` has declared its liveliness token. Returns the exit code (the roles that
    never came are printed).
    """
    roles = list(options.roles)
    with Bus("launcher", options.namespace, options.zenoh.config()) as bus:
        watch = RoleWatch(bus)
        send_start = bus.publisher(bus.keys.start, realtime=False)
        missing = watch.wait(set(roles), options.timeout_s)
        if missing:
            print(f"[start] not ready after {options.timeout_s:g} s: {', '.join(sorted(missing))}")
            return RunFailed.exit_code
        t0 = time.time() + (START_DELAY_S if options.clock == "wall" else 0.0)
        send_start("start", {"t0_wall_s": t0, "clock": options.clock, "roles": roles})
        time.sleep(0.5)  # let the message leave before the session closes
        print(f"[start] started {len(roles)} processes in namespace {options.namespace} ({options.clock} clock)")
        return EXIT_OK
