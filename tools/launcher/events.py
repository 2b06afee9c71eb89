"""The team's safe stops and resumes on the launcher's console, as the agents' diagnostics bring them.

A follower that loses every path to the leader brakes to a controlled stop and resumes when a path
is back; it records both as events in its diagnostics (``diag/agent/<id>``, about once a second).
The monitor puts them into the recording; this puts them on the console too, so a user watching
``formation run`` sees them during the run and not only in metrics.json afterwards. The plant's
own events (watchdog) are already in its log lines, which the launcher echoes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

SHOWN_KINDS = ("safe_stop", "resume")


class EventEcho:
    """Say each new safe stop or resume once (diagnostics repeat their last events every time)."""

    def __init__(self, say: Callable[[str], None]):
        self.say = say
        self._seen: set[tuple[str, float, int, str]] = set()

    def on_diag(self, role: str, body: Any) -> None:
        """One diagnostics message of ``role``: free-form, so anything malformed is skipped."""
        events = body.get("events") if isinstance(body, dict) else None
        if not isinstance(events, list):
            return
        for ev in events:
            if not isinstance(ev, dict) or ev.get("kind") not in SHOWN_KINDS:
                continue
            t_s, robot, text = ev.get("t_s"), ev.get("robot"), ev.get("text")
            if not isinstance(t_s, (int, float)) or not isinstance(text, str):
                continue
            key = (role, float(t_s), robot if isinstance(robot, int) else -1, str(ev["kind"]))
            if key in self._seen:
                continue
            self._seen.add(key)
            self.say(f"t = {float(t_s):.2f} s: {' '.join(text.split())}")


def watch_events(bus: Any, say: Callable[[str], None], enabled: bool = True) -> EventEcho | None:
    """Subscribe the launcher's bus to every process's diagnostics and echo the events (None: off)."""
    if not enabled:
        return None
    echo = EventEcho(say)
    bus.subscribe(f"{bus.keys.root}/diag/**", "diag", lambda env, fields: echo.on_diag(fields["role"], fields["body"]))
    return echo
