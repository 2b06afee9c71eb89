"""Stand-ins for a process's bus and shell, for unit tests of the loops without Zenoh."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any

from formation.net.admission import Admission
from formation.net.bus import Keys
from formation.net.inbox import Arrival, Inbox, Kind
from formation.net.shell import ProcessShell
from formation.net.wire import Envelope
from formation.options import ProcessOptions
from formation.scenario import Scenario


class FakeBus:
    """Records what is published (key, type, fields) and which keys are subscribed."""

    def __init__(self, namespace: str = "test"):
        self.keys = Keys(namespace)
        self.sent: list[tuple[str, str, dict[str, Any]]] = []
        self.subscribed: dict[str, tuple[str, Callable]] = {}
        self.rejected: Counter[str] = Counter()

    def publisher(self, key: str, realtime: bool = True) -> Callable[[str, dict[str, Any]], None]:
        return lambda msg_type, fields: self.sent.append((key, msg_type, fields))

    def subscribe(self, key: str, expect: str, handler: Callable) -> None:
        self.subscribed[key] = (expect, handler)

    def reject(self, reason: str, detail: str, sender: str | None = None) -> None:
        self.rejected[reason] += 1

    def rejected_by_sender(self) -> dict[str, dict[str, int]]:
        return {}

    def watch_alive(self, on_change: Callable) -> None:
        pass

    def of_type(self, msg_type: str) -> list[dict[str, Any]]:
        return [f for _, t, f in self.sent if t == msg_type]


class FakeShell:
    """What the loops use of a ProcessShell; ``inbox`` is a real Inbox, filled by the test."""

    def __init__(self, scenario: Scenario, role: str, clock: str = "lockstep", lockstep_timeout_s: float = 0.2):
        self.scenario = scenario
        self.role = role
        self.clock = clock
        self.options = ProcessOptions(clock=clock, lockstep_timeout_s=lockstep_timeout_s)
        self.inbox = Inbox()
        self.bus = FakeBus()
        self.bus.admission = Admission(scenario, clock, role)  # the loops tell it the schedule's state
        self.stop_reason: str | None = None
        self.launcher_lost: str | None = None  # as the real shell: why the launcher is gone (None: it is not)

    @property
    def stopping(self) -> bool:
        return self.stop_reason is not None

    write_json = ProcessShell.write_json  # writes into options.out, as the real shell does


def arrival(kind: Kind, fields: dict[str, Any], sender: int | None = None, time_s: float = 0.0) -> Arrival:
    return Arrival(kind, sender, Envelope(kind.value, "test", 1, time_s), fields, time_s)
