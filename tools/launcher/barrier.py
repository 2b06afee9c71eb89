"""The start barrier: wait until every role's liveliness token is up, then publish ``start``.

:class:`RoleWatch` is used by the launcher (``formation run``) and by ``formation start`` (the
barrier alone, for processes started by hand). ``formation start`` is the run's launcher role: it
declares ``alive/launcher`` before ``start`` (which lists it), stays until every process of the run
has gone, then publishes ``stop`` (``"end"``). Killing it stops the run (the processes stop, the
robots brake), as killing ``formation run`` does.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from formation.errors import EXIT_OK, BadInput, RunFailed
from formation.net import wire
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

    def wait_gone(self, roles: set[str]) -> None:
        """Block until none of ``roles`` has a token any more (the run's processes have all ended)."""
        with self._cond:
            while roles & self.alive:
                self._cond.wait(0.5)


def start_run(options: StartOptions) -> int:
    """``formation start``: for processes started by hand, wait for their tokens and start the run.

    The same barrier as the launcher's without spawning anything: the run starts once every role
    in ``options.roles`` has declared its liveliness token. Returns the exit code (the roles that
    never came are printed).
    """
    from .safety import other_launcher, refusal, start_fields, stop_fields

    roles = list(options.roles)
    scenario = options.scenario.load() if options.scenario is not None else None
    with Bus("launcher", options.namespace, options.session_config()) as bus:
        if other_launcher(bus):
            raise BadInput(refusal(options.namespace))
        watch = RoleWatch(bus)
        send_stop = bus.publisher(bus.keys.stop, realtime=False)
        missing = watch.wait(set(roles), options.timeout_s)
        if missing:
            print(f"[start] not ready after {options.timeout_s:g} s: {', '.join(sorted(missing))}")
            return RunFailed.exit_code
        bus.declare_alive()  # before start, which lists it: the processes stop when it vanishes
        t0 = time.time() + (START_DELAY_S if options.clock == "wall" else 0.0)
        fields = start_fields(t0, options.clock, roles, scenario)
        # without the scenario's duration and rates, only a version 1 start is complete
        version = wire.SENT_VERSION if scenario is not None else 1
        bus.session.put(bus.keys.start, wire.encode("start", "launcher", 1, fields, version=version))
        print(f"[start] started {len(roles)} processes in namespace {options.namespace} ({options.clock} clock)")
        reason = "interrupted"  # unless every process ends by itself (Ctrl-C: KeyboardInterrupt)
        try:
            watch.wait_gone(set(roles))
            reason = "end"
        finally:
            send_stop("stop", stop_fields(reason))
            time.sleep(0.3)  # let the message leave before the session closes
        print("[start] every process has ended")
        return EXIT_OK
