"""What the three cores share: the nominal message sizes of the fault model and the event log."""

from __future__ import annotations

from typing import Any

# Nominal message sizes (bytes) for the fault model's rate limit; fixed so that the in-process
# simulation and the networked run see the same serialisation times.
SIZE_BYTES = {"sensor": 120, "actuation": 110, "share": 200}

EVENTS_KEPT = 200  # events reported in diagnostics (the newest)


def add_event(events: list[dict[str, Any]], t_s: float, robot: int, kind: str, text: str) -> None:
    """Append one event (``t_s`` simulated s) to ``events``, the form diagnostics report."""
    events.append({"t_s": t_s, "robot": robot, "kind": kind, "text": text})
