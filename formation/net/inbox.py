"""Messages handed from Zenoh's threads to a process's main thread, as typed :class:`Arrival` s.

A subscription's handler (``Inbox.handler(kind, sender)``) puts every validated message in the
inbox with what the subscription knows: the kind of message, the robot whose key it came on, and
the wall-clock instant it arrived. The main thread drains the inbox and routes on ``kind`` and
``sender``, never on strings.
"""

from __future__ import annotations

import enum
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .wire import Envelope


class Kind(enum.Enum):
    """What an arrival is (the subscription it came from)."""

    SENSOR = "sensor"
    SHARE = "share"
    CMD = "cmd"
    CLOCK = "clock"
    DIAG = "diag"
    ALIVE = "alive"  # a liveliness change (no envelope: fields role, up)


@dataclass(frozen=True)
class Arrival:
    """One received message. ``sender``: the robot whose key it came on (None when the key names no
    robot, or many: the monitor's wildcards); ``time_s``: wall-clock arrival, epoch s."""

    kind: Kind
    sender: int | None
    envelope: Envelope | None
    fields: dict[str, Any]
    time_s: float


class Inbox:
    """Arrivals from Zenoh's threads, queued for the main thread."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._items: deque[Arrival] = deque()
        self.stopped = False
        self._want = 1  # wake the main thread once this many items are queued

    def put(self, kind: Kind, envelope: Envelope | None, fields: dict[str, Any], sender: int | None = None) -> None:
        self._append(Arrival(kind, sender, envelope, fields, time.time()))

    def _append(self, item: Any) -> None:
        with self._cond:
            self._items.append(item)
            if len(self._items) >= self._want:
                self._cond.notify()

    def handler(self, kind: Kind, sender: int | None = None) -> Callable[[Envelope, dict[str, Any]], None]:
        """A subscription handler queueing what it receives as ``kind`` from ``sender``."""
        return lambda env, fields: self.put(kind, env, fields, sender)

    def stop(self) -> None:
        with self._cond:
            self.stopped = True
            self._cond.notify_all()

    def drain(self, timeout: float | None, want: int = 1) -> list[Arrival]:
        """Everything queued; waits up to ``timeout`` s (None: no wait) until ``want`` items are queued.

        A lockstep loop that knows it needs n more messages passes ``want=n`` and is woken once, not
        n times: on two cores, the wake-ups of eight processes are most of a lockstep tick's cost.
        """
        return self._take(timeout, want)

    def _take(self, timeout: float | None, want: int) -> list[Any]:
        with self._cond:
            if len(self._items) < want and not self.stopped and timeout is not None and timeout > 0:
                self._want = max(1, want)
                deadline = time.monotonic() + timeout
                while len(self._items) < self._want and not self.stopped:
                    left = deadline - time.monotonic()
                    if left <= 0 or not self._cond.wait(left):
                        break
                self._want = 1
            items = list(self._items)
            self._items.clear()
            return items
