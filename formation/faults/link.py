"""The fault process of one directed link: netem's feature set, seeded per link, in simulated time.

:meth:`LinkFaults.admit` decides for each message received on the link whether it is dropped,
delayed, duplicated or reordered, and when each copy is delivered. Plain numpy; it never reads the
wall clock: all times are simulated seconds supplied by the caller, so a lockstep run repeats exactly.

Order of the per-message decisions (netem's order where it has one): outage, random loss,
Gilbert-Elliott loss, serialisation (rate limit), delay and jitter, reorder, duplication. Random
numbers are drawn for every admitted message whatever its fate, from two streams per link (events,
jitter), so changing e.g. the loss does not shift which jitter sample a later message gets, and a
link's behaviour does not depend on any other link. A message the receiver refuses before admission
(:meth:`LinkFaults.refuse`: see :mod:`formation.faults.injector`) draws nothing, so it does not shift
the decisions for the messages after it either.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .spec import CHANNEL_INDEX, Link, LinkFaultSpec, check_channel, link_name

# Generator seeds are [seed, _SEED_DOMAIN, channel index, sender, receiver, stream]: the domain tag keeps the
# fault streams apart from the plant's disturbance generators, which are seeded with [seed, robot].
_SEED_DOMAIN = 0x6E6574  # "net"
_EVENT_STREAM, _JITTER_STREAM = 0, 1
_BLOCK = 256  # messages' worth of random numbers drawn at once (a speed-up; the sequence stays deterministic)
_EVENTS = 5  # uniforms per message: random loss, GE loss, GE transition, duplicate, reorder
_PARETO_SHAPE = 3.0  # as iproute2's pareto table; > 2 so the jitter has a finite variance
_DELAY_RECORD = 10_000  # latencies kept per link for the p50/p99 report (the most recent ones)

# Reasons a receiver refuses a message before the link model sees it (counted here, decided by the injector).
REFUSAL_REASONS = ("dropped_future", "dropped_queue_full")
COUNTER_KEYS = (
    "sent",
    "delivered",
    "dropped_random",
    "dropped_burst",
    "dropped_outage",
    "duplicated",
    "reordered",
    "delayed",
    *REFUSAL_REASONS,
)


def _seed_int(x: int) -> int:
    # SeedSequence takes non-negative ints only; zigzag keeps distinct ids distinct
    return 2 * x if x >= 0 else -2 * x - 1


class LinkFaults:
    """The fault process of one directed link, fed with the messages received on it in send order.

    Seeded from ``[seed, domain, channel, sender, receiver, stream]`` so its behaviour depends only on those,
    not on which other links exist or when it was created. ``outages`` are (start_s, end_s) windows.
    """

    def __init__(
        self,
        spec: LinkFaultSpec,
        seed: int,
        channel: str,
        sender: int,
        receiver: int,
        outages: tuple[tuple[float, float], ...] = (),
    ):
        check_channel(channel)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
        spec.check(link_name(channel, sender, receiver))
        self.spec = spec
        self.link: Link = (channel, sender, receiver)
        self.outages = tuple(outages)
        self._null = spec.is_null() and not self.outages  # fast path: nothing to draw
        if not self._null:  # a null link never draws, so it needs no generators
            base = [seed, _SEED_DOMAIN, CHANNEL_INDEX[channel], _seed_int(sender), _seed_int(receiver)]
            self._event_rng = np.random.default_rng([*base, _EVENT_STREAM])
            self._jitter_rng = np.random.default_rng([*base, _JITTER_STREAM])
        self._delay_s = spec.delay_ms / 1000.0
        self._jitter_s = spec.jitter_ms / 1000.0
        self._corr = spec.delay_correlation
        self._s_per_byte = 8.0 / spec.rate_limit_bps if spec.rate_limit_bps > 0 else 0.0
        self._events: list[list[float]] = []
        self._jitters: list[list[float]] = []
        self._k = 0
        self._bad = False  # Gilbert-Elliott state; starts good
        self._jitter_prev: float | None = None  # the correlated jitter of the previous message, s
        self._busy_until_s = -math.inf  # when the serialisation queue is free again
        self._record = np.zeros(_DELAY_RECORD)  # latencies of delivered copies, s (ring buffer)
        self._recorded = 0
        self.sent = 0
        self.delivered = 0
        self.dropped_random = 0
        self.dropped_burst = 0
        self.dropped_outage = 0
        self.duplicated = 0
        self.reordered = 0
        self._since_reorder = 0
        self.delayed = 0
        self.dropped_future = 0  # refused by the receiver: sent implausibly far ahead of its clock
        self.dropped_queue_full = 0  # refused by the receiver: the link's queue was full

    @property
    def null(self) -> bool:
        """True when this link passes every message through unchanged, at its send time."""
        return self._null

    def _fresh_jitter(self, shape: tuple[int, int]) -> np.ndarray:
        """Zero-mean jitter samples, s."""
        rng, j = self._jitter_rng, self._jitter_s
        dist = self.spec.jitter_distribution
        if dist == "uniform":
            return j * rng.uniform(-1.0, 1.0, shape)
        if dist == "normal":
            return j * rng.standard_normal(shape)
        return j * (rng.pareto(_PARETO_SHAPE, shape) - 1.0 / (_PARETO_SHAPE - 1.0))

    def _draw(self) -> tuple[list[float], list[float]]:
        if self._k == len(self._events):
            self._events = self._event_rng.random((_BLOCK, _EVENTS)).tolist()
            # jitter is only drawn when configured; the stream is this link's own, so nothing else shifts
            self._jitters = self._fresh_jitter((_BLOCK, 2)).tolist() if self._jitter_s > 0 else [[0.0, 0.0]] * _BLOCK
            self._k = 0
        k = self._k
        self._k += 1
        return self._events[k], self._jitters[k]

    def _keep(self, latency_s: float) -> None:
        self._record[self._recorded % _DELAY_RECORD] = latency_s
        self._recorded += 1
        if latency_s > 0:
            self.delayed += 1

    def refuse(self, reason: str) -> None:
        """Count a message the receiver dropped before admission (``reason`` one of :data:`REFUSAL_REASONS`).

        It counts as sent on this link, draws no random numbers and takes no place in the serialisation
        queue, so the link's later decisions are those it would make had the message never arrived.
        """
        if reason not in REFUSAL_REASONS:
            raise ValueError(f"unknown refusal reason {reason!r} (known: {', '.join(REFUSAL_REASONS)})")
        self.sent += 1
        setattr(self, reason, getattr(self, reason) + 1)

    def admit(self, t_send_s: float, size_bytes: int = 100) -> list[float]:
        """Pass one message sent at ``t_send_s`` (simulated s) of ``size_bytes`` through the link.

        Returns its delivery times in s: empty = dropped, two entries = duplicated (original first).
        Call once per message, in send order.
        """
        self.sent += 1
        if self._null:
            self.delivered += 1
            return [t_send_s]
        s = self.spec
        (u_loss, u_ge_loss, u_ge_step, u_dup, u_reorder), (fresh0, fresh1) = self._draw()

        # Gilbert-Elliott: the message meets the current state, then the chain steps (netem's order);
        # it steps for every message, dropped or not
        if self._bad:
            burst_lost = u_ge_loss < s.ge_1_h
            self._bad = not (u_ge_step < s.ge_r)
        else:
            burst_lost = u_ge_loss < s.ge_1_k
            self._bad = u_ge_step < s.ge_p

        # the jitter chain also advances for every message, so a drop does not change later delays
        prev = fresh0 if self._jitter_prev is None else self._jitter_prev
        jitter0 = self._corr * prev + (1.0 - self._corr) * fresh0
        self._jitter_prev = jitter0

        if any(a <= t_send_s < b for a, b in self.outages):
            self.dropped_outage += 1
            return []
        if u_loss < s.loss:
            self.dropped_random += 1
            return []
        if burst_lost:
            self.dropped_burst += 1
            return []

        # drops happen before the queue, so a lost message does not use the link's capacity
        finish = t_send_s
        tx = size_bytes * self._s_per_byte
        if self._s_per_byte > 0:
            finish = max(t_send_s, self._busy_until_s) + tx
            self._busy_until_s = finish
        delay = max(0.0, self._delay_s + jitter0)
        if delay > 0:
            # netem: a message is a candidate once gap-1 messages went the delayed way since the last one
            if self._since_reorder < s.reorder_gap - 1 or not u_reorder < s.reorder:
                self._since_reorder += 1
            else:
                self._since_reorder = 0
                self.reordered += 1
                delay = 0.0
        times = [finish + delay]
        if u_dup < s.duplicate:
            self.duplicated += 1
            copy_finish = finish
            if self._s_per_byte > 0:  # the copy is serialised after the original
                copy_finish = self._busy_until_s = finish + tx
            # the copy's jitter follows the original's as the next sample of the chain would
            jitter1 = self._corr * jitter0 + (1.0 - self._corr) * fresh1
            times.append(copy_finish + max(0.0, self._delay_s + jitter1))
        for t in times:
            self._keep(t - t_send_s)
        self.delivered += len(times)
        return times

    def delays_ms(self) -> np.ndarray:
        """The recorded latencies (delivery - send) of the most recent delivered copies, oldest first, ms."""
        n = min(self._recorded, _DELAY_RECORD)
        start = self._recorded % _DELAY_RECORD if self._recorded > _DELAY_RECORD else 0
        return np.roll(self._record, -start)[:n] * 1000.0

    def counters(self) -> dict[str, Any]:
        """Message counts, and the latency of delivered copies (mean, p50, p99, ms; 0 when none recorded).

        ``sent`` is every message received on the link; ``delivered`` counts copies (a duplicate is two);
        ``dropped_*`` say why the others were lost.
        """
        out: dict[str, Any] = {k: getattr(self, k) for k in COUNTER_KEYS}
        d = self.delays_ms()
        if d.size:
            p50, p99 = np.percentile(d, [50, 99])
            out.update(delay_mean_ms=float(d.mean()), delay_p50_ms=float(p50), delay_p99_ms=float(p99))
        else:
            out.update(delay_mean_ms=0.0, delay_p50_ms=0.0, delay_p99_ms=0.0)
        return out
