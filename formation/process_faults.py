"""Scheduled process faults: freeze or kill a process of the team at a time, optionally restart it.

A scenario's ``[[process_faults]]`` tables (beside the network faults of ``[network]``)::

    [[process_faults]]
    role = "agent/3"      # agent/<follower id> or leader
    at_s = 4.0            # run time (s since t0) the fault begins
    action = "kill"       # "freeze" (SIGSTOP, then SIGCONT) or "kill" (SIGKILL)
    duration_s = 1.0      # freeze: how long it stays stopped; kill: how long it stays dead
    restart = true        # kill only: start it again after duration_s (it rejoins the running team)

The launcher (``formation run``, wall clock only: processes that stop in real time have no meaning
against a clock the plant owns) applies them; the in-process simulation has no processes and
ignores them (``formation simulate``), and ``formation sweep`` varies them only with ``--clock
wall`` (a spec's ``[[process_faults]]`` variants; an in-process or lockstep sweep refuses them).
An agent restarted mid-run starts fresh: its fractional memory and adaptive gains begin from zero,
as at the start of a run (no checkpoint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .config import as_table, fail, from_table, require

ACTIONS = ("freeze", "kill")


@dataclass(frozen=True)
class ProcessFault:
    """One scheduled fault of one process (times in run seconds)."""

    role: str
    at_s: float
    action: str
    duration_s: float = 1.0
    restart: bool = False

    def check(self, where: str) -> None:
        require(self.action in ACTIONS, where, "action", self.action, f"unknown action (known: {', '.join(ACTIONS)})")
        require(math.isfinite(self.at_s) and self.at_s >= 0, where, "at_s", self.at_s, "must be >= 0 and finite")
        require(self.duration_s > 0, where, "duration_s", self.duration_s, "must be > 0")
        require(
            not (self.restart and self.action == "freeze"),
            where,
            "restart",
            self.restart,
            "only a killed process is restarted (a frozen one resumes by itself)",
        )

    @property
    def end_s(self) -> float:
        """When a frozen process resumes, or a killed one is restarted."""
        return self.at_s + self.duration_s


def roles_of(robot_ids: tuple[int, ...], leader_id: int) -> tuple[str, ...]:
    """The roles a process fault may name: every agent and the leader (the plant owns the robots
    and the monitor commands nothing: faults of theirs are not experiments on the control)."""
    return (*(f"agent/{r}" for r in robot_ids if r != leader_id), "leader")


def parse_process_faults(rows: Any, where: str, robot_ids: tuple[int, ...], leader_id: int) -> tuple[ProcessFault, ...]:
    """Validate ``[[process_faults]]`` (unknown keys, unknown roles and overlaps are errors)."""
    if not isinstance(rows, list):
        fail(where, "", rows, "expected a list of [[process_faults]] tables")
    known = roles_of(robot_ids, leader_id)
    out = []
    for k, row in enumerate(rows):
        here = f"{where}[{k}]"
        fault = from_table(ProcessFault, row, here)
        require(fault.role in known, here, "role", fault.role, f"not a role of the team (known: {', '.join(known)})")
        for j, other in enumerate(out):
            if other.role == fault.role and fault.at_s < other.end_s and other.at_s < fault.end_s:
                fail(here, "at_s", fault.at_s, f"overlaps process_faults[{j}] of {fault.role}")
        out.append(fault)
    return tuple(sorted(out, key=lambda f: f.at_s))


def process_faults_table(faults: tuple[ProcessFault, ...]) -> list[dict[str, Any]]:
    """The TOML rows of ``faults`` (the inverse of :func:`parse_process_faults`)."""
    return [as_table(f) for f in faults]
