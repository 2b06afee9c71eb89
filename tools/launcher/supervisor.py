"""What the launcher does to its children during a wall-clock run: scheduled process faults and the
restart policy.

- Process faults (the scenario's ``[[process_faults]]``, :mod:`formation.process_faults`): at
  ``at_s`` of run time a child is frozen (SIGSTOP, then SIGCONT after ``duration_s``) or killed
  (SIGKILL, and with ``restart = true`` started again after ``duration_s``). A fault names a role;
  when several agents share one process, the whole process is frozen or killed.
- ``--restart agents``: an agent process that exits with an error (not a divergence: that would
  only diverge again) is started again at once instead of ending the run, at most
  ``MAX_RESTARTS`` times per process.

A restarted process gets ``--join T0``: it skips the start barrier and runs from the current tick
of the run started at T0 with a fresh core (an agent's fractional memory and adaptive gains start
from zero). Every action is an event (run time, role, text) that goes into ``metrics.json`` and, as
the launcher's ``diag`` message, to the monitor (which logs it to the recording).
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from formation.errors import Diverged

if TYPE_CHECKING:
    from .launcher import Child, Launcher

MAX_RESTARTS = 3  # per process, by the restart policy


@dataclass(frozen=True)
class Action:
    """One thing to do to a role's process at run time ``t_s``."""

    t_s: float
    what: str  # freeze, resume, kill, restart
    role: str


def _robot_of(role: str) -> int | None:
    _, _, rest = role.partition("/")
    return int(rest) if rest.isdigit() else None


class Supervisor:
    """Applies the scenario's process faults and the restart policy to the launcher's children."""

    def __init__(self, launcher: Launcher, t0_wall_s: float, send_diag: Callable[[str, dict[str, Any]], None]):
        self.launcher = launcher
        self.t0 = t0_wall_s
        self.send_diag = send_diag
        self.policy = launcher.restart
        self.actions: list[Action] = []
        for f in launcher.scenario.process_faults:
            self.actions.append(Action(f.at_s, f.action, f.role))
            if f.action == "freeze":
                self.actions.append(Action(f.end_s, "resume", f.role))
            elif f.restart:
                self.actions.append(Action(f.end_s, "restart", f.role))
        self.actions.sort(key=lambda a: a.t_s)
        self.events: list[dict[str, Any]] = []
        self.restarts: Counter[str] = Counter()
        self._deliberate: set[int] = set()  # pids this supervisor killed (their exit is no failure)
        self._waiting: set[str] = set()  # child roles killed, to be restarted later

    # ------------------------------------------------------------ helpers
    def now_s(self) -> float:
        return time.time() - self.t0

    def child_of(self, role: str) -> Child | None:
        for c in self.launcher.children:
            if role == c.role or role in getattr(c, "roles", [c.role]):
                return c
        return None

    def event(self, role: str, kind: str, text: str) -> None:
        ev = {"t_s": round(self.now_s(), 3), "robot": _robot_of(role), "kind": kind, "role": role, "text": text}
        self.events.append(ev)
        self.launcher.say(f"t = {ev['t_s']:.2f} s: {text}")
        try:
            self.send_diag("diag", {"role": "launcher", "body": {"events": list(self.events)}})
        except Exception as exc:  # the report must not stop the run
            self.launcher.say(f"could not publish the event: {exc}")

    def waiting(self, child: Child) -> bool:
        """The child is down on purpose and will be started again (the run is not over)."""
        return child.role in self._waiting

    # ------------------------------------------------------------ scheduled faults
    def poll(self) -> None:
        """Apply every action that is due."""
        now = self.now_s()
        while self.actions and self.actions[0].t_s <= now:
            a = self.actions.pop(0)
            c = self.child_of(a.role)
            if c is None or c.proc is None:
                continue
            if a.what == "freeze":
                self._signal(c, signal.SIGSTOP)
                self.event(a.role, "process_freeze", f"process fault: {c.name} frozen (SIGSTOP)")
            elif a.what == "resume":
                self._signal(c, signal.SIGCONT)
                self.event(a.role, "process_resume", f"process fault: {c.name} resumed (SIGCONT)")
            elif a.what == "kill":
                self._deliberate.add(c.proc.pid)
                if any(b.what == "restart" and b.role == a.role for b in self.actions):
                    self._waiting.add(c.role)
                self._signal(c, signal.SIGKILL)
                self.event(a.role, "process_kill", f"process fault: {c.name} killed (SIGKILL)")
            elif a.what == "restart":
                self._waiting.discard(c.role)
                if c.proc.poll() is None:  # it never died (the kill came after its end)
                    continue
                self.respawn(c, f"process fault: {c.name} restarted; it rejoins the run")

    @staticmethod
    def _signal(c: Child, sig: signal.Signals) -> None:
        try:
            c.proc.send_signal(sig)
        except ProcessLookupError:
            pass

    def respawn(self, c: Child, text: str) -> None:
        """Start ``c`` again, joining the running run (no start barrier)."""
        self.restarts[c.role] += 1
        if "--join" not in c.argv:
            c.argv = [*c.argv, "--join", repr(self.t0)]
        self.launcher.respawn(c)
        self.event(c.role, "process_restart", text)

    # ------------------------------------------------------------ exits
    def handles(self, c: Child, rc: int) -> bool:
        """A child exited with ``rc`` during the run: True when that is handled here (deliberate, or
        restarted by the policy), False when it is a failure of the run. Asked at every poll."""
        if c.proc is not None and c.proc.pid in self._deliberate:
            return True
        if rc in (0, Diverged.exit_code):
            return False
        if self.policy == "agents" and c.role.startswith("agent") and self.restarts[c.role] < MAX_RESTARTS:
            self.event(c.role, "process_crash", f"{c.name} exited with code {rc}")
            self.respawn(c, f"restart policy: {c.name} started again ({self.restarts[c.role] + 1} of {MAX_RESTARTS})")
            return True
        return False


def popen_child(argv: list[str], env: dict[str, str]) -> subprocess.Popen:
    """A child process as the launcher starts it: its own process group (a terminal's Ctrl-C reaches
    only the launcher), output piped to the launcher, and standard input a pipe the launcher holds
    (end of file tells the child the launcher is gone, however it died)."""
    return subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.PIPE,
        env=env,
        start_new_session=True,
    )
