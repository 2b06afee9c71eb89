"""Network fault model: netem's feature set, applied per directed link where messages are received.

The kernel's netem is not available on the target machines, so faults are injected by the
*receiver*: every message that arrives on a link passes through that link's fault process, which
decides whether it is dropped, delayed, duplicated or reordered, and when each copy is delivered.
Plain numpy, no Zenoh, no wall clock: all times are simulated seconds supplied by the caller, so a
lockstep run repeats exactly. One job per module:

- :mod:`.spec`: the settings (:class:`LinkFaultSpec` per link, :class:`NetworkSpec` for the network:
  channel defaults, per-link overrides, scheduled :class:`Outage` windows);
- :mod:`.parse`: reading a scenario's ``[network]`` table (:func:`parse_network`; its docstring shows
  the layout);
- :mod:`.link`: one link's seeded fault process (:class:`LinkFaults`: delay and jitter, correlation,
  Bernoulli and Gilbert-Elliott loss, duplication, reordering, rate limit, outages);
- :mod:`.injector`: what one receiving process holds (:class:`FaultInjector`: admission on arrival,
  the bounded per-link queues, hand-over when due, counters).
"""

from .injector import FUTURE_TOLERANCE_S, QUEUE_LIMIT, FaultInjector
from .link import COUNTER_KEYS, REFUSAL_REASONS, LinkFaults
from .parse import parse_network
from .spec import (
    CHANNELS,
    JITTER_DISTRIBUTIONS,
    Link,
    LinkFaultSpec,
    LinkOverride,
    NetworkSpec,
    Outage,
    check_channel,
    link_name,
)

__all__ = [
    "CHANNELS",
    "COUNTER_KEYS",
    "FUTURE_TOLERANCE_S",
    "JITTER_DISTRIBUTIONS",
    "QUEUE_LIMIT",
    "REFUSAL_REASONS",
    "FaultInjector",
    "Link",
    "LinkFaultSpec",
    "LinkFaults",
    "LinkOverride",
    "NetworkSpec",
    "Outage",
    "check_channel",
    "link_name",
    "parse_network",
]
