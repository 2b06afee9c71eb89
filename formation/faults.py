"""Network fault model: netem's feature set, applied per directed link where messages are received.

The kernel's netem is not available on the target machines, so faults are injected by the
*receiver*: every message that arrives on a link is passed through :meth:`LinkFaults.admit`, which
decides whether it is dropped, delayed, duplicated or reordered, and when each copy is delivered.
The model is plain numpy, knows nothing about Zenoh and never reads the wall clock: all times are
simulated seconds supplied by the caller, so a lockstep run repeats exactly.

A *link* is ``(channel, sender, receiver)`` with robot ids as ints:

- ``"sensor"``: the plant -> robot i's controller (sender = receiver = i);
- ``"actuation"``: robot i's controller -> the plant (sender = receiver = i);
- ``"share"``: robot j -> robot i's controller (sender j, receiver i, j != i).

Scenario file layout (the ``[network]`` table; every key optional)::

    [network.share]           # defaults for every inter-robot link (LinkFaultSpec keys)
    delay_ms = 20.0
    loss = 0.2
    [network.sensor]          # defaults for every sensor link
    [network.actuation]       # defaults for every actuation link
    [[network.links]]         # one link's settings on top of its channel's defaults
    channel = "share"
    sender = 1
    receiver = 2
    loss = 0.5
    [[network.outages]]       # messages sent in [start_s, end_s) are dropped
    channel = "share"         # optional; absent = every channel
    robot = 1                 # or sender and/or receiver; absent = every robot
    start_s = 5.0
    end_s = 8.0

Order of the per-message decisions in :meth:`LinkFaults.admit` (netem's order where it has one):
outage, random loss, Gilbert-Elliott loss, serialisation (rate limit), delay and jitter, reorder,
duplication. Random numbers are drawn for every message whatever its fate, from two streams per
link (events, jitter), so changing e.g. the loss does not shift which jitter sample a later message
gets, and a link's behaviour does not depend on any other link.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import typing
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import ScenarioError, as_table, check_keys, coerce, fail, from_table, require, required

CHANNELS = ("sensor", "actuation", "share")
JITTER_DISTRIBUTIONS = ("uniform", "normal", "pareto")
Link = tuple[str, int, int]  # (channel, sender, receiver)

# Generator seeds are [seed, _SEED_DOMAIN, channel index, sender, receiver, stream]: the domain tag keeps the
# fault streams apart from the plant's disturbance generators, which are seeded with [seed, robot].
_SEED_DOMAIN = 0x6E6574  # "net"
_CHANNEL_INDEX = {c: k for k, c in enumerate(CHANNELS)}  # fixed: part of every link's seed
_EVENT_STREAM, _JITTER_STREAM = 0, 1
_BLOCK = 256  # messages' worth of random numbers drawn at once (a speed-up; the sequence stays deterministic)
_EVENTS = 5  # uniforms per message: random loss, GE loss, GE transition, duplicate, reorder
_PARETO_SHAPE = 3.0  # as iproute2's pareto table; > 2 so the jitter has a finite variance
_DELAY_RECORD = 10_000  # latencies kept per link for the p50/p99 report (the most recent ones)
_COUNTER_KEYS = (
    "sent",
    "delivered",
    "dropped_random",
    "dropped_burst",
    "dropped_outage",
    "duplicated",
    "reordered",
    "delayed",
)


def _probability(where: str, key: str, value: float) -> None:
    require(0.0 <= value <= 1.0, where, key, value, "a probability must be in [0, 1]")


@dataclass(frozen=True)
class LinkFaultSpec:
    """Fault settings of one directed link. Every default means "no fault".

    Delay: each message gets ``delay_ms`` plus a jitter sample, clipped at >= 0 (clipping raises
    the mean when the jitter is comparable to the delay). What ``jitter_ms`` means depends on
    ``jitter_distribution``:

    - ``"uniform"``: uniform on [-jitter_ms, +jitter_ms];
    - ``"normal"``: normal with standard deviation jitter_ms;
    - ``"pareto"``: heavy upper tail: jitter_ms * (L - 1/(a-1)), L a Lomax (Pareto II) variable with shape
      a = 3 and scale 1, centred so the mean delay stays delay_ms; it reaches down to -jitter_ms / 2 and has
      standard deviation ~0.87 jitter_ms.

    ``delay_correlation`` c (netem-style): jitter_n = c * jitter_{n-1} + (1 - c) * fresh_n. As in netem, this
    also shrinks the jitter's spread (stationary variance is (1-c)/(1+c) of the fresh samples'); c = 1 freezes
    the jitter at the first message's sample.

    Loss: ``loss`` is an independent Bernoulli probability per message. Bursty loss is a Gilbert-Elliott chain
    with netem's parameters: ``ge_p`` (good -> bad per message), ``ge_r`` (bad -> good), ``ge_1_h`` (loss
    probability in the bad state, netem's 1-h) and ``ge_1_k`` (loss probability in the good state, netem's
    1-k). The chain starts in the good state; with ge_p = 0 and ge_1_k = 0 it never loses anything. The mean
    loss is ge_1_k * r/(p+r) + ge_1_h * p/(p+r); the mean bad spell is 1/r messages.

    ``duplicate``: probability a message is delivered twice; the copy gets its own (correlated) jitter
    sample and is serialised after the original. ``reorder``: probability a message skips the delay and is
    delivered as soon as it is serialised, overtaking delayed ones; with ``reorder_gap`` N, only a message
    that follows N-1 delayed ones is a candidate (netem's "reorder P gap N" with "delay"; no
    effect without a delay). ``rate_limit_bps`` (0 = none): each link has a serialisation queue; a message
    occupies it for size_bytes * 8 / rate seconds, starting when it is sent or when the previous message
    finished, whichever is later; the delay is added after serialisation.
    """

    delay_ms: float = 0.0  # mean extra delay, ms
    jitter_ms: float = 0.0  # spread of the delay, ms (see the class docstring per distribution)
    jitter_distribution: str = "uniform"
    delay_correlation: float = 0.0  # 0..1
    loss: float = 0.0  # probability
    ge_p: float = 0.0  # probability per message, good -> bad
    ge_r: float = 1.0  # probability per message, bad -> good
    ge_1_h: float = 1.0  # loss probability in the bad state
    ge_1_k: float = 0.0  # loss probability in the good state
    duplicate: float = 0.0  # probability
    reorder: float = 0.0  # probability
    reorder_gap: int = 1  # netem's gap: after a reordered message, the next gap-1 are always delayed
    rate_limit_bps: float = 0.0  # bits per second; 0 = unlimited

    def check(self, where: str) -> None:
        for key in ("delay_ms", "jitter_ms", "rate_limit_bps"):
            v = getattr(self, key)
            require(math.isfinite(v) and v >= 0, where, key, v, "must be a finite number >= 0")
        require(
            self.jitter_distribution in JITTER_DISTRIBUTIONS,
            where,
            "jitter_distribution",
            self.jitter_distribution,
            f"unknown distribution (known: {', '.join(JITTER_DISTRIBUTIONS)})",
        )
        require(self.reorder_gap >= 1, where, "reorder_gap", self.reorder_gap, "must be an integer >= 1")
        for key in ("delay_correlation", "loss", "ge_p", "ge_r", "ge_1_h", "ge_1_k", "duplicate", "reorder"):
            _probability(where, key, getattr(self, key))

    def is_null(self) -> bool:
        """True when these settings can never change a message (whatever the inert keys say)."""
        ge_silent = self.ge_1_k == 0 and (self.ge_p == 0 or self.ge_1_h == 0)
        return (
            self.delay_ms == 0
            and self.jitter_ms == 0
            and self.loss == 0
            and ge_silent
            and self.duplicate == 0
            and self.rate_limit_bps == 0
        )


_SPEC_FIELDS = tuple(f.name for f in dataclasses.fields(LinkFaultSpec))
_SPEC_HINTS = typing.get_type_hints(LinkFaultSpec)


@dataclass(frozen=True)
class LinkOverride:
    """Settings for one link on top of its channel's defaults (``[[network.links]]``)."""

    channel: str
    sender: int
    receiver: int
    settings: tuple[tuple[str, Any], ...]  # (LinkFaultSpec key, value) in file order

    def applies_to(self, channel: str, sender: int, receiver: int) -> bool:
        return (channel, sender, receiver) == (self.channel, self.sender, self.receiver)


@dataclass(frozen=True)
class Outage:
    """A scheduled cut: messages *sent* in [start_s, end_s) on every matching link are dropped.

    ``None`` means "any": no channel = every channel; ``robot`` = every link the robot sends or receives
    on; ``sender`` / ``receiver`` = links from / to that robot (both = one link). ``end_s`` may be inf.
    """

    start_s: float  # simulated time, s
    end_s: float  # simulated time, s
    channel: str | None = None
    robot: int | None = None
    sender: int | None = None
    receiver: int | None = None

    def applies_to(self, channel: str, sender: int, receiver: int) -> bool:
        if self.channel is not None and channel != self.channel:
            return False
        if self.robot is not None and self.robot not in (sender, receiver):
            return False
        if self.sender is not None and sender != self.sender:
            return False
        return self.receiver is None or receiver == self.receiver


@dataclass(frozen=True)
class NetworkSpec:
    """The whole network's faults: per-channel defaults, per-link overrides and scheduled outages."""

    sensor: LinkFaultSpec = field(default_factory=LinkFaultSpec)
    actuation: LinkFaultSpec = field(default_factory=LinkFaultSpec)
    share: LinkFaultSpec = field(default_factory=LinkFaultSpec)
    links: tuple[LinkOverride, ...] = ()
    outages: tuple[Outage, ...] = ()

    def link(self, channel: str, sender: int, receiver: int) -> LinkFaultSpec:
        """The resolved settings of one link: its channel's defaults with any override applied."""
        _check_channel(channel)
        spec = getattr(self, channel)
        for o in self.links:
            if o.applies_to(channel, sender, receiver):
                spec = dataclasses.replace(spec, **dict(o.settings))
        return spec

    def outage_windows(self, channel: str, sender: int, receiver: int) -> tuple[tuple[float, float], ...]:
        """(start_s, end_s) of every outage that cuts this link."""
        return tuple((o.start_s, o.end_s) for o in self.outages if o.applies_to(channel, sender, receiver))

    def is_null(self) -> bool:
        """True when nothing that can affect a message is configured."""
        return (
            not self.outages
            and all(getattr(self, c).is_null() for c in CHANNELS)
            and all(self.link(o.channel, o.sender, o.receiver).is_null() for o in self.links)
        )

    def with_share_overrides(
        self, latency_ms: float | None = None, jitter_ms: float | None = None, loss: float | None = None
    ) -> NetworkSpec:
        """The same network with command-line values forced on every inter-robot (share) link.

        They replace the share defaults and win over ``[[network.links]]`` settings of share links too.
        ``latency_ms`` is the mean delay (``delay_ms``), ms; ``jitter_ms`` ms; ``loss`` a probability.
        """
        given = {"delay_ms": latency_ms, "jitter_ms": jitter_ms, "loss": loss}
        changes = {k: float(v) for k, v in given.items() if v is not None}
        # the link settings' own checks, so the rules live in one place; the message names the argument
        try:
            dataclasses.replace(self.share, **changes).check("command line")
        except ScenarioError as exc:
            raise ScenarioError(str(exc).replace("delay_ms =", "latency_ms =", 1)) from None
        if not changes:
            return self
        links = tuple(
            dataclasses.replace(o, settings=tuple({**dict(o.settings), **changes}.items()))
            if o.channel == "share"
            else o
            for o in self.links
        )
        return dataclasses.replace(self, share=dataclasses.replace(self.share, **changes), links=links)

    def as_table(self) -> dict[str, Any]:
        """The network as a TOML-ready ``[network]`` table that :func:`parse_network` reads back equal."""
        out: dict[str, Any] = {c: as_table(getattr(self, c)) for c in CHANNELS}
        out["links"] = [
            {"channel": o.channel, "sender": o.sender, "receiver": o.receiver, **dict(o.settings)} for o in self.links
        ]
        out["outages"] = [{k: v for k, v in dataclasses.asdict(o).items() if v is not None} for o in self.outages]
        return out


def _check_channel(channel: str) -> None:
    if channel not in _CHANNEL_INDEX:
        raise ValueError(f"unknown channel {channel!r} (known: {', '.join(CHANNELS)})")


def link_name(channel: str, sender: int, receiver: int) -> str:
    """The link's key in counters and reports: ``"share:1->2"``."""
    return f"{channel}:{sender}->{receiver}"


# ---------------------------------------------------------------- reading [network]


def _read_channel(table: dict, where: str) -> str:
    channel = coerce(str, table["channel"], where, "channel")
    require(channel in CHANNELS, where, "channel", channel, f"unknown channel (known: {', '.join(CHANNELS)})")
    return channel


def _read_robot(table: dict, key: str, where: str, robot_ids: tuple[int, ...]) -> int:
    robot = coerce(int, table[key], where, key)
    require(
        robot in robot_ids,
        where,
        key,
        robot,
        f"robot {robot} is not in the scenario (robots: {', '.join(map(str, robot_ids))})",
    )
    return robot


def _check_link(channel: str, sender: int, receiver: int, where: str) -> None:
    # sensor and actuation links join robot i's controller and the plant; both are filed under i
    if channel == "share":
        require(
            sender != receiver, where, "receiver", receiver, f"a robot does not share with itself (sender = {sender})"
        )
    else:
        require(
            sender == receiver,
            where,
            "receiver",
            receiver,
            f"a {channel} link joins robot i's controller and the plant: sender and receiver must both be i "
            f"(sender = {sender})",
        )


def _array_of_tables(table: dict, key: str, where: str) -> list:
    value = table.get(key, [])
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        fail(where, key, value, f"expected [[{where.rsplit(': ', 1)[-1]}.{key}]] tables")
    return value


def parse_network(table: dict, where: str, robot_ids: tuple[int, ...]) -> NetworkSpec:
    """Validate a ``[network]`` table (see the module docstring) for a scenario with ``robot_ids``.

    ``where`` prefixes every message (``"paper.toml: network"``). Unknown keys, impossible values, links that
    do not exist and empty outage windows raise :class:`~formation.config.ScenarioError` naming key and value.
    """
    check_keys(table, (*CHANNELS, "links", "outages"), where)
    defaults = {c: from_table(LinkFaultSpec, table.get(c, {}), f"{where}.{c}") for c in CHANNELS}

    links: list[LinkOverride] = []
    seen: dict[Link, int] = {}
    for k, lt in enumerate(_array_of_tables(table, "links", where)):
        w = f"{where}.links[{k}]"
        check_keys(lt, ("channel", "sender", "receiver", *_SPEC_FIELDS), w)
        for key in ("channel", "sender", "receiver"):
            required(lt, key, w)
        channel = _read_channel(lt, w)
        sender = _read_robot(lt, "sender", w, robot_ids)
        receiver = _read_robot(lt, "receiver", w, robot_ids)
        _check_link(channel, sender, receiver, w)
        link = (channel, sender, receiver)
        if link in seen:
            fail(w, "receiver", receiver, f"link {link_name(*link)} is already set in links[{seen[link]}]")
        seen[link] = k
        settings = tuple((name, coerce(_SPEC_HINTS[name], lt[name], w, name)) for name in lt if name in _SPEC_HINTS)
        # range checks on the resolved link, so they name this table's keys
        dataclasses.replace(defaults[channel], **dict(settings)).check(w)
        links.append(LinkOverride(channel, sender, receiver, settings))

    outages: list[Outage] = []
    for k, ot in enumerate(_array_of_tables(table, "outages", where)):
        w = f"{where}.outages[{k}]"
        check_keys(ot, ("channel", "robot", "sender", "receiver", "start_s", "end_s"), w)
        start = coerce(float, required(ot, "start_s", w), w, "start_s")
        end = coerce(float, required(ot, "end_s", w), w, "end_s")
        require(math.isfinite(start) and start >= 0, w, "start_s", start, "must be a finite time >= 0 (s)")
        require(start < end, w, "start_s", start, f"must be before end_s = {end!r} (an empty window)")
        channel = _read_channel(ot, w) if "channel" in ot else None
        ids = {
            key: _read_robot(ot, key, w, robot_ids) if key in ot else None for key in ("robot", "sender", "receiver")
        }
        if ids["robot"] is not None and (ids["sender"] is not None or ids["receiver"] is not None):
            fail(w, "robot", ids["robot"], "give either robot (all its links) or sender/receiver, not both")
        if channel is not None and ids["sender"] is not None and ids["receiver"] is not None:
            _check_link(channel, ids["sender"], ids["receiver"], w)
        outages.append(Outage(start, end, channel, ids["robot"], ids["sender"], ids["receiver"]))

    return NetworkSpec(defaults["sensor"], defaults["actuation"], defaults["share"], tuple(links), tuple(outages))


# ---------------------------------------------------------------- one link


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
        _check_channel(channel)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
        spec.check(link_name(channel, sender, receiver))
        self.spec = spec
        self.link: Link = (channel, sender, receiver)
        self.outages = tuple(outages)
        self._null = spec.is_null() and not self.outages  # fast path: nothing to draw
        base = [seed, _SEED_DOMAIN, _CHANNEL_INDEX[channel], _seed_int(sender), _seed_int(receiver)]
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
        """Message counts, and the latency of delivered copies (mean, p50, p99, ms; 0 when none recorded)."""
        out: dict[str, Any] = {k: getattr(self, k) for k in _COUNTER_KEYS}
        d = self.delays_ms()
        if d.size:
            p50, p99 = np.percentile(d, [50, 99])
            out.update(delay_mean_ms=float(d.mean()), delay_p50_ms=float(p50), delay_p99_ms=float(p99))
        else:
            out.update(delay_mean_ms=0.0, delay_p50_ms=0.0, delay_p99_ms=0.0)
        return out


def _zero_counters() -> dict[str, Any]:
    return {**{k: 0 for k in _COUNTER_KEYS}, "delay_mean_ms": 0.0, "delay_p50_ms": 0.0, "delay_p99_ms": 0.0}


# ---------------------------------------------------------------- one receiving process


class FaultInjector:
    """Faults for the messages one process receives: admit on arrival, hand over when due.

    :meth:`receive` is called as each message arrives (with the simulated time it was sent);
    :meth:`due` is called at the receiver's ticks and returns what has been delivered by then. Each
    link's :class:`LinkFaults` is created on its first message. With a null spec nothing is drawn:
    a message received at t is due at t.
    """

    def __init__(self, spec: NetworkSpec, seed: int):
        self.spec = spec
        self.seed = seed
        self.null = spec.is_null()
        self._links: dict[Link, LinkFaults] = {}
        self._passed: dict[Link, int] = {}  # null spec: messages per link
        self._queue: list[tuple[float, int, str, int, Any]] = []  # (delivery s, admission no., channel, sender, msg)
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
        return lf

    def receive(
        self, channel: str, sender: int, receiver: int, t_send_s: float, message: Any, size_bytes: int = 100
    ) -> list[float]:
        """Admit ``message`` sent at ``t_send_s`` (simulated s) and queue it; returns its delivery times, s."""
        if self.null:
            _check_channel(channel)
            key = (channel, sender, receiver)
            self._passed[key] = self._passed.get(key, 0) + 1
            heapq.heappush(self._queue, (t_send_s, next(self._order), channel, sender, message))
            return [t_send_s]
        times = self.link(channel, sender, receiver).admit(t_send_s, size_bytes)
        for t in times:
            heapq.heappush(self._queue, (t, next(self._order), channel, sender, message))
        return times

    def due(self, now_s: float) -> list[tuple[str, int, Any]]:
        """Pop every queued message delivered by ``now_s`` (s): (channel, sender, message), in delivery order."""
        out = []
        q = self._queue
        # a tolerance far below one physics step: a delay of a whole number of periods is due at that
        # tick, not one later through float rounding (t_send + delay vs. step / rate)
        while q and q[0][0] <= now_s + 1e-12:
            _, _, channel, sender, message = heapq.heappop(q)
            out.append((channel, sender, message))
        return out

    @property
    def pending(self) -> int:
        """Messages admitted but not yet due."""
        return len(self._queue)

    def next_due_s(self) -> float | None:
        """Delivery time of the earliest queued message, s (None when the queue is empty)."""
        return self._queue[0][0] if self._queue else None

    def counters(self) -> dict[str, dict[str, Any]]:
        """Counters of every link seen so far, keyed ``"share:1->2"``."""
        out = {link_name(*k): lf.counters() for k, lf in self._links.items()}
        for k, n in self._passed.items():
            out[link_name(*k)] = {**_zero_counters(), "sent": n, "delivered": n}
        return out
