"""The network fault settings: what one link does (:class:`LinkFaultSpec`) and the whole network's
defaults, per-link overrides and scheduled outages (:class:`NetworkSpec`). Plain frozen dataclasses;
reading them from a scenario file is :mod:`formation.faults.parse`, acting on them :mod:`.link`.

A *link* is ``(channel, sender, receiver)`` with robot ids as ints:

- ``"sensor"``: the plant -> robot i's controller (sender = receiver = i);
- ``"actuation"``: robot i's controller -> the plant (sender = receiver = i);
- ``"share"``: robot j -> robot i's controller (sender j, receiver i, j != i).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any

from ..config import ScenarioError, as_table, require

CHANNELS = ("sensor", "actuation", "share")
JITTER_DISTRIBUTIONS = ("uniform", "normal", "pareto")
Link = tuple[str, int, int]  # (channel, sender, receiver)

CHANNEL_INDEX = {c: k for k, c in enumerate(CHANNELS)}  # fixed: part of every link's seed


def check_channel(channel: str) -> None:
    """A ValueError unless ``channel`` is one of :data:`CHANNELS` (a programming error, not bad input)."""
    if channel not in CHANNEL_INDEX:
        raise ValueError(f"unknown channel {channel!r} (known: {', '.join(CHANNELS)})")


def link_name(channel: str, sender: int, receiver: int) -> str:
    """The link's key in counters and reports: ``"share:1->2"``."""
    return f"{channel}:{sender}->{receiver}"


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
        """A :class:`~formation.config.ScenarioError` naming ``where``, the key and the value if a setting
        is out of range."""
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


SPEC_FIELDS = tuple(f.name for f in dataclasses.fields(LinkFaultSpec))
SPEC_HINTS = typing.get_type_hints(LinkFaultSpec)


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
        check_channel(channel)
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
        """The network as a TOML-ready ``[network]`` table that
        :func:`~formation.faults.parse.parse_network` reads back equal."""
        out: dict[str, Any] = {c: as_table(getattr(self, c)) for c in CHANNELS}
        out["links"] = [
            {"channel": o.channel, "sender": o.sender, "receiver": o.receiver, **dict(o.settings)} for o in self.links
        ]
        out["outages"] = [{k: v for k, v in dataclasses.asdict(o).items() if v is not None} for o in self.outages]
        return out
