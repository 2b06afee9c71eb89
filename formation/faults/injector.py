"""Faults for the messages one process receives: admit on arrival, hand over when due.

Every receiving core (plant, leader, followers) owns a :class:`FaultInjector`. A message passes two
plausibility gates before the link's fault process (:class:`~formation.faults.link.LinkFaults`) sees it:

1. **Send time.** A message whose send time is not finite, or lies more than :data:`FUTURE_TOLERANCE_S`
   ahead of the receiver's clock, is refused (counted ``dropped_future``). A delay only makes a message
   later, so this is the same as refusing one due later than the link's largest delay plus the tolerance,
   without needing a largest delay (normal and Pareto jitter have none). The receiver's clock is the
   ``now_s`` it passes to :meth:`FaultInjector.receive`, else the latest time it asked :meth:`~FaultInjector.due`
   for; before either, only non-finite times are refused. A legitimate sender is at most about one control
   period (at most 1 s: control_hz >= 1) plus the wall-clock skew ahead, far inside the tolerance.
2. **Queue space.** Each link holds at most :data:`QUEUE_LIMIT` messages admitted but not yet handed over;
   a message arriving at a full link is refused (``dropped_queue_full``): *drop-newest*, netem's tail
   drop. Why the newest: the queued messages already have their delivery times and have taken their
   place in the link's serialisation queue, so evicting one would undo decisions already reported and
   leave its capacity used by a message that never arrives; a refused newcomer draws no random numbers
   and takes no capacity, so the link goes on exactly as if it had never been sent. With gate 1, what
   fills a queue is traffic with plausible times (a rate limit below the message rate, a flood), which
   the link drains by itself.

So memory per link is bounded (QUEUE_LIMIT + 1 entries: a duplicate may add two) whatever arrives, and
in a normal run neither gate fires: a link holds about rate x (delay + one period) messages (100 Hz
shares with a 1 s delay: about 100). Refused messages change no decision for the messages after them.
"""

from __future__ import annotations

import heapq
import itertools
import math
from typing import Any

from .link import LinkFaults
from .spec import Link, NetworkSpec, link_name

QUEUE_LIMIT = 4096  # messages per link admitted but not yet handed over (netem's default limit is 1000 packets)
FUTURE_TOLERANCE_S = 5.0  # how far a send time may lie ahead of the receiver's clock, s


class FaultInjector:
    """Faults for the messages one process receives: admit on arrival, hand over when due.

    :meth:`receive` is called as each message arrives (with the simulated time it was sent);
    :meth:`due` is called at the receiver's ticks and returns what has been delivered by then. Each
    link's :class:`LinkFaults` is created on its first message. With a null spec nothing is drawn:
    a message received at t is due at t. The gates against implausible send times and full queues
    are described in the module docstring; ``queue_limit`` and ``future_tolerance_s`` override them.
    """

    def __init__(
        self,
        spec: NetworkSpec,
        seed: int,
        queue_limit: int = QUEUE_LIMIT,
        future_tolerance_s: float = FUTURE_TOLERANCE_S,
    ):
        if isinstance(queue_limit, bool) or not isinstance(queue_limit, int) or queue_limit < 1:
            raise ValueError(f"queue_limit = {queue_limit!r}: must be an integer >= 1")
        if not future_tolerance_s >= 0:
            raise ValueError(f"future_tolerance_s = {future_tolerance_s!r}: must be >= 0 (s)")
        self.spec = spec
        self.seed = seed
        self.null = spec.is_null()
        self.queue_limit = queue_limit
        self.future_tolerance_s = future_tolerance_s
        self.clock_s = -math.inf  # the receiver's latest known time, s (-inf: not known yet)
        self._latest_send_s = math.inf  # the latest plausible send time, s: clock + tolerance once known
        self._links: dict[Link, LinkFaults] = {}
        self._queued: dict[Link, int] = {}  # per link: admitted, not yet handed over
        self._queue: list[tuple[float, int, Link, Any]] = []  # (delivery s, admission no., link, message)
        self._order = itertools.count()

    def link(self, channel: str, sender: int, receiver: int) -> LinkFaults:
        """The link's fault process (created on first use)."""
        key = (channel, sender, receiver)
        lf = self._links.get(key)
        if lf is None:
            lf = LinkFaults(
                self.spec.link(channel, sender, receiver),
                self.seed,
                channel,
                sender,
                receiver,
                self.spec.outage_windows(channel, sender, receiver),
            )
            self._links[key] = lf
            self._queued[key] = 0
        return lf

    def receive(
        self,
        channel: str,
        sender: int,
        receiver: int,
        t_send_s: float,
        message: Any,
        size_bytes: int = 100,
        now_s: float | None = None,
    ) -> list[float]:
        """Admit ``message`` sent at ``t_send_s`` (simulated s) and queue it; returns its delivery times, s
        (empty: dropped or refused). ``now_s``: the receiver's present, s, if it knows it (see the module
        docstring); otherwise the time of the latest :meth:`due` call stands for it."""
        key = (channel, sender, receiver)
        lf = self._links.get(key)
        if lf is None:
            lf = self.link(channel, sender, receiver)
        if now_s is not None:
            self._advance_clock(now_s)
        # one chained test refuses NaN, +-inf and times beyond the clock plus the tolerance
        if not (-math.inf < t_send_s < math.inf and t_send_s <= self._latest_send_s):
            lf.refuse("dropped_future")
            return []
        queued = self._queued[key]
        if queued >= self.queue_limit:
            lf.refuse("dropped_queue_full")
            return []
        times = lf.admit(t_send_s, size_bytes)
        for t in times:
            heapq.heappush(self._queue, (t, next(self._order), key, message))
        self._queued[key] = queued + len(times)
        return times

    def _advance_clock(self, now_s: float) -> None:
        if now_s > self.clock_s:  # the clock never goes back (and a NaN does not move it)
            self.clock_s = now_s
            self._latest_send_s = now_s + self.future_tolerance_s

    def due(self, now_s: float) -> list[tuple[str, int, Any]]:
        """Pop every queued message delivered by ``now_s`` (s): (channel, sender, message), in delivery order."""
        if now_s > self.clock_s:
            self._advance_clock(now_s)
        out = []
        q = self._queue
        # a tolerance far below one physics step: a delay of a whole number of periods is due at that
        # tick, not one later through float rounding (t_send + delay vs. step / rate)
        while q and q[0][0] <= now_s + 1e-12:
            _, _, key, message = heapq.heappop(q)
            self._queued[key] -= 1
            out.append((key[0], key[1], message))
        return out

    @property
    def pending(self) -> int:
        """Messages admitted but not yet due."""
        return len(self._queue)

    def queued(self, channel: str, sender: int, receiver: int) -> int:
        """Messages of one link admitted but not yet handed over."""
        return self._queued.get((channel, sender, receiver), 0)

    def next_due_s(self) -> float | None:
        """Delivery time of the earliest queued message, s (None when the queue is empty)."""
        return self._queue[0][0] if self._queue else None

    def link_counters(self) -> dict[Link, dict[str, Any]]:
        """Counters of every link seen so far (see :meth:`LinkFaults.counters`), keyed by link."""
        return {k: lf.counters() for k, lf in self._links.items()}

    def counters(self) -> dict[str, dict[str, Any]]:
        """:meth:`link_counters` keyed ``"share:1->2"``, ready for JSON."""
        return {link_name(*k): c for k, c in self.link_counters().items()}
