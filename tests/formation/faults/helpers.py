"""Shared by the fault model's tests: a link fed at a fixed period, a binomial bound, a [network] table."""

from __future__ import annotations

import math
import tomllib

from formation.faults import LinkFaults, LinkFaultSpec

ROBOTS = (1, 2, 3, 6)


SEED = 7


def run_link(spec: LinkFaultSpec, n: int, period_s: float = 0.01, seed: int = SEED, **kw) -> tuple[LinkFaults, list]:
    """Admit n messages sent every period_s on share 1->2; the delivery times of each."""
    lf = LinkFaults(spec, seed, "share", 1, 2, **kw)
    return lf, [lf.admit(k * period_s) for k in range(n)]


def binomial_ok(count: int, n: int, p: float, sigmas: float = 4.0) -> bool:
    return abs(count - n * p) <= sigmas * math.sqrt(n * p * (1 - p))


FAULTY = LinkFaultSpec(
    delay_ms=20.0, jitter_ms=8.0, jitter_distribution="pareto", loss=0.1, ge_p=0.05, ge_r=0.4, duplicate=0.05
)


VALID = """
[network.share]
delay_ms = 20.0
jitter_ms = 5
jitter_distribution = "normal"
loss = 0.2
[network.sensor]
delay_ms = 2.0
[[network.links]]
channel = "share"
sender = 1
receiver = 2
loss = 0.5
[[network.outages]]
channel = "share"
robot = 1
start_s = 5.0
end_s = 8.0
[[network.outages]]
sender = 2
receiver = 3
start_s = 1.0
end_s = inf
"""


def network(extra: str = "", base: str = VALID) -> dict:
    return tomllib.loads(base + extra)["network"]
