"""Several agents in one process: one Zenoh session, one main thread stepping every hosted agent.

A large team on a small machine cannot afford a process (and a session, and a mesh of links) per
follower. An :class:`AgentHost` runs the :class:`~formation.net.control_loop.ControlLoop` of
several followers in one process. What each agent knows does not change: every hosted agent keeps
its own core (with its own fault injector), its own subscriptions (its sensor key and the share
keys of the robots it hears, so a share between two agents of the same process still goes through
Zenoh and its receiving link's faults) and its own role, ``agent/<id>``: its messages go out under
that role, it declares the liveliness token ``alive/agent/<id>`` (so the start barrier and the
monitor see the same roles as with one process per agent) and writes ``diag/agent-<id>.json``.

The host's main thread drains one :class:`HostInbox` (every arrival tagged with the agent whose
subscription received it) and hands each arrival to its agent's loop.

- lockstep: per tick, every agent whose inputs are in runs at once; the host then waits, with one
  wake-up, for as many messages as its agents still miss in all. No agent depends on another's
  message of the same tick (a share is used from the next share tick on), so the order in which the
  hosted agents step does not matter and the run still equals the in-process simulation.
- wall clock: after each drain every agent runs the tick that is due, if any; the host sleeps
  until the earliest instant one of them must look again.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

from formation.errors import LockstepTimeout

from .control_loop import ControlCore, ControlLoop, run_on_clock
from .inbox import Arrival, Inbox, Kind
from .shell import ProcessShell
from .wire import Envelope

log = logging.getLogger("formation.net.agent_host")


class HostInbox(Inbox):
    """Arrivals of several loops, tagged with the loop's index, queued for one main thread.

    The shell's inbox interface (``put``, ``handler``, ``drain``, ``stop``, ``stopped``), so it can
    replace a shell's inbox (the shell's signal handler wakes it); :meth:`view` gives each loop the
    ``handler`` its subscriptions use.
    """

    def put_for(self, index: int, kind: Kind, env: Envelope | None, fields: dict[str, Any], sender: int | None) -> None:
        self._append((index, Arrival(kind, sender, env, fields, time.time())))

    def put(self, kind: Kind, envelope: Envelope | None, fields: dict[str, Any], sender: int | None = None) -> None:
        self.put_for(-1, kind, envelope, fields, sender)

    def handler(self, kind: Kind, sender: int | None = None) -> Callable[[Envelope, dict[str, Any]], None]:
        return self.view(-1).handler(kind, sender)

    def view(self, index: int) -> _InboxView:
        return _InboxView(self, index)

    def drain(self, timeout: float | None, want: int = 1) -> list[tuple[int, Arrival]]:  # type: ignore[override]
        """Everything queued, as (loop index, arrival); waits up to ``timeout`` s for ``want`` items."""
        return self._take(timeout, want)


class _InboxView:
    """One loop's side of a :class:`HostInbox`: its subscriptions' handlers tag what they queue."""

    def __init__(self, inbox: HostInbox, index: int):
        self.inbox, self.index = inbox, index

    def handler(self, kind: Kind, sender: int | None = None) -> Callable[[Envelope, dict[str, Any]], None]:
        put, index = self.inbox.put_for, self.index
        return lambda env, fields: put(index, kind, env, fields, sender)


class AgentHost:
    """The control loops of ``cores`` (one per hosted robot, role ``agent/<robot>``) in one process."""

    def __init__(self, shell: ProcessShell, cores: Sequence[ControlCore], role_of: Callable[[int], str]):
        self.shell = shell
        self.inbox = HostInbox()
        shell.inbox = self.inbox  # the shell's stop (a signal, a stop message) wakes the host's wait
        self.loops = [
            ControlLoop(shell, core, role=role_of(core.robot), inbox=self.inbox.view(i)) for i, core in enumerate(cores)
        ]
        self.drains = 0  # wake-ups of the main thread (a figure for the benchmarks)

    @property
    def roles(self) -> list[str]:
        return [loop.role for loop in self.loops]

    def _route(self, items: list[tuple[int, Arrival]], feed: bool) -> None:
        self.drains += 1
        if not items:
            return
        by_loop: dict[int, list[Arrival]] = {}
        for index, a in items:
            by_loop.setdefault(index, []).append(a)
        for index, arrivals in by_loop.items():
            if 0 <= index < len(self.loops):
                self.loops[index]._take(arrivals, feed=feed)

    def run(self) -> int:
        """Declare every hosted agent's token (after all subscriptions), wait for the start, run."""
        for role in self.roles:
            if role != self.shell.role:  # the shell declares its own role's token in wait_start
                self.shell.bus.declare_alive_as(role)
        if run_on_clock(self.shell, self.run_lockstep, self.run_wall):
            for loop in self.loops:  # one line per hosted agent, as a process of its own writes it
                log.info("%s done: %d ticks (%s)", loop.role, loop.ticks_done, self.shell.stop_reason or "end of run")
        return 0

    def run_lockstep(self) -> None:
        loops = self.loops
        sched = loops[0].sched
        timeout = loops[0].lockstep_timeout_s
        for k, step in sched.control_ticks():
            pending = list(loops)
            deadline = time.monotonic() + timeout
            while pending:
                if self.shell.stopping:
                    return
                still: list[ControlLoop] = []
                missing = 0
                for loop in pending:
                    what = loop.lockstep_missing(k, step)
                    if what:
                        still.append(loop)
                        missing += len(what)
                    else:
                        loop.lockstep_tick(k, step)
                pending = still
                if not pending:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    first = pending[0]
                    raise self._timeout(first, k, step, first.lockstep_missing(k, step))
                self._route(self.inbox.drain(min(left, 0.5), want=missing), feed=False)

    @staticmethod
    def _timeout(loop: ControlLoop, k: int, step: int, missing: list[str]) -> LockstepTimeout:
        return loop.lockstep_timeout(k, step, missing)

    def run_wall(self, t0: float) -> None:
        for loop in self.loops:
            loop.wall_begin(t0)
        active = list(self.loops)
        while active and not self.shell.stopping:
            now = time.time()
            for loop in active:
                if now > loop.end_wall_s:
                    loop.wall_over()
            active = [loop for loop in active if not loop.wall_done]
            if not active:
                break
            wake = min(loop.wall_wake_s(now) for loop in active)
            self._route(self.inbox.drain(max(0.0, wake - now)), feed=True)
            now = time.time()
            for loop in active:
                loop.wall_act(now)
            active = [loop for loop in active if not loop.wall_done]

    def diagnostics(self) -> dict[str, dict[str, Any]]:
        """Each hosted agent's diagnostics, by role."""
        return {loop.role: loop.diagnostics() for loop in self.loops}
