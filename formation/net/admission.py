"""What a receiver admits: the one place where a decoded message is checked against the run.

:func:`formation.net.wire.decode` says whether bytes are a well-formed message; :class:`Admission`
says whether that message can be true here and now (docs/wire-contract.md, "Plausibility"), with
the pure checks of :mod:`formation.net.wire_checks`:

- **owner**: the envelope's ``sender`` owns the key (``ctl/*`` only from ``launcher``), the
  ``robot`` field is the key's robot and a robot of the scenario, a diag's ``role`` is its sender;
- **stamps**: ``step`` and ``t_s`` agree for the message's type;
- **schedule**: no step beyond the run's end, nor beyond what the schedule allows now. Wall clock:
  the step of the wall clock since ``t0`` plus one control period (before ``t0`` is known: one
  control period past step 0). Lockstep: the newest step this receiver knows plus its tolerance:
  0 for the plant (it owns the clock and knows the step it published last), one control period for
  a controller (past the tick whose command it is about to send: the plant's next sample and a
  neighbour's share of the next tick may come before its own next tick). The monitor runs no tick
  and commands nothing: in lockstep it admits any step up to the run's end (messages on different
  keys overtake each other by several ticks under load; a forged future message costs at most a
  wrong recording, a refused real one a hole in it);
- **start**: lists every role the scenario needs and a ``t0_wall_s`` close to now.

The receive path (:meth:`formation.net.bus.Bus.subscribe`) calls :meth:`Admission.check` on every
decoded message when the process's shell has attached one; the loops tell it the schedule's state
with one call each (:meth:`Admission.started`, :meth:`Admission.known_step`). A refused message
raises :class:`~formation.net.wire.WireError` there and is counted by :class:`Rejections`: per
reason and per sender, logged for the first of each (reason, sender), then one summary line per
``SUMMARY_PERIOD_S`` while rejections go on.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from ..scenario import Scenario
from . import wire_checks
from .wire import Envelope, WireError
from .wire_schema import Reason

log = logging.getLogger("formation.net.admission")

SUMMARY_PERIOD_S = 5.0
UNKNOWN_SENDER = "?"  # a message rejected before its envelope was read
STAMPED = ("sensor", "cmd", "share", "clock")  # types that carry step and t_s
OWNERS_KEPT = 4096  # (key, sender) pairs whose ownership is remembered


def required_start_roles(scenario: Scenario) -> set[str]:
    """Roles a start must list for a receiver of ``scenario``: the leader and every follower's agent.

    The robot side (``plant`` or several ``plant/<ids>``) is checked separately (every robot must be
    covered, see :func:`plants_cover`); the monitor and the launcher are not required, since a team
    started by hand may run without a monitor and version 1 launchers do not list themselves.
    """
    return {"leader", *(f"agent/{f.id}" for f in scenario.followers)}


def plants_cover(roles: list[str], robot_ids: tuple[int, ...]) -> list[int]:
    """Robots of ``robot_ids`` that no robot-side role in ``roles`` speaks for (empty: all covered)."""
    covered: set[int] = set()
    for role in roles:
        kind, robots = wire_checks.role_robots(role)
        if kind != "plant":
            continue
        if robots is None:
            return []
        covered.update(robots)
    return [r for r in robot_ids if r not in covered]


class Rejections:
    """Counts of refused messages per reason and per sender, with rate-limited logging.

    The first rejection of each (reason, sender) is logged with its detail; after that one summary
    line per ``period_s`` (when rejections keep coming) says how many came since the last line.
    Thread-safe: Zenoh's threads count, the main thread reads.
    """

    def __init__(self, role: str, period_s: float = SUMMARY_PERIOD_S):
        self.role = role
        self.period_s = period_s
        self.by_reason: Counter[str] = Counter()
        self.by_sender: dict[str, Counter[str]] = {}
        self._lock = threading.Lock()
        self._since_summary = 0
        self._last_summary = time.monotonic()

    def count(self, reason: str, sender: str | None, detail: str | Callable[[], str]) -> None:
        """Count one refusal; ``detail`` (or a function making it, called only when it is logged)
        names the key and the problem."""
        sender = sender or UNKNOWN_SENDER
        with self._lock:
            self.by_reason[reason] += 1
            per = self.by_sender.get(sender)
            if per is None:
                per = self.by_sender[sender] = Counter()
            first = per[reason] == 0
            per[reason] += 1
            self._since_summary += 1
            now = time.monotonic()
            summary = None
            if not first and now - self._last_summary >= self.period_s:
                summary = (self._since_summary, now - self._last_summary, dict(self.by_reason))
                self._since_summary = 0
                self._last_summary = now
        if first:
            text = detail() if callable(detail) else detail
            log.warning("%s: rejected a message (%s, from %s): %s", self.role, reason, sender, text[:300])
        elif summary is not None:
            n, dt, totals = summary
            text = ", ".join(f"{k} {v}" for k, v in sorted(totals.items()))
            log.warning("%s: rejected %d message(s) in the last %.0f s (so far: %s)", self.role, n, dt, text)

    def total(self) -> int:
        with self._lock:
            return sum(self.by_reason.values())

    def reasons(self) -> dict[str, int]:
        with self._lock:
            return dict(self.by_reason)

    def senders(self) -> dict[str, dict[str, int]]:
        """sender -> reason -> count (JSON-ready)."""
        with self._lock:
            return {s: dict(c) for s, c in self.by_sender.items()}


class Admission:
    """The plausibility checks of one receiver of a run of ``scenario`` with clock ``clock``.

    ``role`` decides the lockstep tolerance (see the module's docstring). ``now`` is the wall clock
    (epoch s; a parameter for tests). Thread-safe for its use: the loop's main thread writes single
    attributes, Zenoh's threads read them.
    """

    def __init__(self, scenario: Scenario, clock: str, role: str, now: Callable[[], float] = time.time):
        self.scenario = scenario
        self.clock = clock
        self.role = role
        rates = scenario.rates
        self.physics_hz = rates.physics_hz
        self.control_hz = rates.control_hz
        self.control_steps = rates.steps(rates.control_hz)
        self.leader_id = scenario.leader.id
        self.robot_ids = frozenset(scenario.robot_ids)
        self.total_steps = scenario.control_ticks * self.control_steps
        self.required_roles = required_start_roles(scenario)
        self.now = now
        kind = role.partition("/")[0]
        self.owns_clock = kind == "plant"
        self.follows_traffic = kind not in ("plant", "agent", "agents", "leader")  # the monitor: no tick of its own
        # wall: steps of clock tolerance; lockstep: how far past the newest known step
        self.wall_tolerance = self.control_steps
        # The monitor in lockstep has no bound but the run's end: messages on different keys may
        # overtake each other by more than a few ticks under load (seen with hosted agents: 16-26 of
        # 150 real commands refused with a two-period bound), and a refused real message is a hole
        # in the recording, whereas a forged future one can only mislabel it (the monitor commands
        # nothing).
        ticks = self.control_steps
        self.lockstep_tolerance = 0 if self.owns_clock else self.total_steps if self.follows_traffic else ticks
        # The newest step this receiver knows. A controller is told its tick before it sends the
        # command of it; before the first one, tick 0 is the newest that can exist.
        self.known = 0 if self.owns_clock or self.follows_traffic else -self.control_steps
        self._known_lock = threading.Lock()
        self._owners: dict[tuple[str, str], bool] = {}  # (key, sender) -> owns it
        self.t0_wall_s: float | None = None

    # ------------------------------------------------------------ the schedule's state
    def started(self, t0_wall_s: float, duration_s: float | None = None) -> None:
        """The run started at ``t0_wall_s`` (epoch s); ``duration_s`` from the start, when it says so."""
        self.t0_wall_s = t0_wall_s
        if duration_s is not None:
            ticks = round(duration_s * self.control_hz)
            self.total_steps = max(self.total_steps, ticks * self.control_steps)

    def known_step(self, step: int) -> None:
        """Lockstep: this receiver now knows ``step`` (the plant: it published it; a controller: it is
        about to send its command of that tick). Called before the message that lets others go on."""
        if step > self.known:
            with self._known_lock:  # the monitor's Zenoh threads raise it concurrently
                if step > self.known:
                    self.known = step

    def latest_step(self) -> int:
        """The newest step a message may carry now (never beyond the run's end)."""
        if self.clock == "lockstep":
            latest = self.known + self.lockstep_tolerance
        elif self.t0_wall_s is None:
            latest = self.wall_tolerance  # not started here yet: only the first period can exist
        else:
            latest = wire_checks.latest_allowed_step(
                "wall", self.physics_hz, self.wall_tolerance, t0_wall_s=self.t0_wall_s, now_wall_s=self.now()
            )
        return min(latest, self.total_steps)

    # ------------------------------------------------------------ the check
    def check(self, key: str, msg_type: str, env: Envelope, fields: dict[str, Any]) -> None:
        """Raise WireError (with the sender) unless the decoded message on ``key`` can be true now."""
        sender = env.sender
        try:
            owner = self._owners.get((key, sender))
            if owner is None:
                owner = self._owner(key, sender)
            if not owner:
                raise WireError(Reason.WRONG_SENDER, f"{sender!r} may not put on {key}")
            if msg_type in STAMPED:
                robot = fields.get("robot")
                if robot is not None and robot not in self.robot_ids:
                    raise WireError(Reason.WRONG_ROBOT, f"{key}: robot {robot} is not in the scenario")
                wire_checks.check_robot(key, fields)
                wire_checks.check_stamp(msg_type, fields, self.physics_hz, self.control_hz)
                step = fields["step"]
                wire_checks.check_not_future(step, self.latest_step())
                if self.follows_traffic and self.clock == "lockstep":
                    self.known_step(step)
            elif msg_type == "start":
                self._check_start(fields)
            elif msg_type == "diag" and fields["role"] != sender:
                raise WireError(Reason.WRONG_SENDER, f"{key}: diag of {fields['role']!r} sent by {sender!r}")
        except WireError as exc:
            exc.sender = sender
            raise

    def _owner(self, key: str, sender: str) -> bool:
        """Whether ``sender`` owns ``key`` (:func:`wire_checks.key_owner_ok`), remembered for the next
        message (bounded: a flood of invented senders does not grow it)."""
        owner = wire_checks.key_owner_ok(key, sender, self.leader_id)
        if len(self._owners) < OWNERS_KEPT:
            self._owners[(key, sender)] = owner
        return owner

    def _check_start(self, fields: dict[str, Any]) -> None:
        wire_checks.check_start(fields, self.required_roles, self.now())
        uncovered = plants_cover(fields["roles"], tuple(sorted(self.robot_ids)))
        if uncovered:
            raise WireError(
                Reason.BAD_START, f"start lists no robot side for robot(s) {', '.join(map(str, uncovered))}"
            )
