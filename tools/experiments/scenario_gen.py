"""``formation scenario generate``: a team of any size, for scaling tests and benchmarks.

Shapes (``formation``), with ``spacing_m`` the distance between neighbouring slots:

- ``wedge`` (default): a V behind the leader, two per row, rows ``spacing_m`` apart and
  ``0.8 spacing_m`` either side per row (0.25 m and 0.2 m by default, the original generator's).
- ``line``: a column behind the leader, ``spacing_m`` apart.
- ``grid``: rows of ``ceil(sqrt(n))`` slots behind the leader, ``spacing_m`` apart both ways.
- ``circle``: a ring around the leader with ``spacing_m`` of arc between slots (radius at least
  ``spacing_m``).

Graphs (``graph``), each a spanning tree rooted at the leader plus optional extra links, so every
follower is reachable from the leader (the validator checks it again):

- ``tree`` (default): binary tree (follower k hears follower (k-1)//2; the first hears the leader),
  plus, with ``cross_links``, each second follower hears its row neighbour.
- ``chain``: follower k hears follower k-1; the first hears the leader.
- ``ring``: the chain closed (the first also hears the last): a cycle through every follower.
- ``random-spanning``: follower k hears one robot drawn among the leader and the followers before
  it (seeded), plus, with ``cross_links``, one more such robot for every third follower.

Initial positions are the slots displaced by up to ``0.6 spacing_m`` (seeded). Everything else
(robot, reference, gains) is the paper's.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np

from formation import scenario as scenario_mod
from formation.scenario import FollowerSpec, Scenario

GRAPHS = ("tree", "chain", "ring", "random-spanning")
FORMATIONS = ("wedge", "line", "grid", "circle")


def slots(n: int, formation: str, spacing_m: float) -> list[tuple[float, float]]:
    """Offsets (m, relative to the leader's head point) of ``n`` followers in ``formation``."""
    if formation == "wedge":
        return [
            (-spacing_m * (k // 2 + 1), (1 if k % 2 == 0 else -1) * 0.8 * spacing_m * (k // 2 + 1)) for k in range(n)
        ]
    if formation == "line":
        return [(-spacing_m * (k + 1), 0.0) for k in range(n)]
    if formation == "grid":
        cols = math.ceil(math.sqrt(n))
        return [(-spacing_m * (k // cols + 1), spacing_m * (k % cols - (cols - 1) / 2)) for k in range(n)]
    if formation == "circle":
        radius = max(spacing_m, n * spacing_m / (2 * math.pi))
        return [
            (radius * math.cos(math.pi + 2 * math.pi * k / n), radius * math.sin(math.pi + 2 * math.pi * k / n))
            for k in range(n)
        ]
    raise ValueError(f"formation {formation!r}: must be one of {', '.join(FORMATIONS)}")


def hearing(ids: list[int], leader: int, graph: str, cross_links: bool, rng: np.random.Generator) -> list[list[int]]:
    """Who each follower hears from, for ``graph`` (see the module docstring)."""
    n = len(ids)
    if graph == "tree":
        hears = [[leader] if k == 0 else [ids[(k - 1) // 2]] for k in range(n)]
        if cross_links:
            for k in range(1, n, 2):
                if ids[k - 1] not in hears[k]:
                    hears[k].append(ids[k - 1])
        return hears
    if graph in ("chain", "ring"):
        hears = [[leader] if k == 0 else [ids[k - 1]] for k in range(n)]
        if graph == "ring" and n > 1:
            hears[0].append(ids[-1])
        return hears
    if graph == "random-spanning":
        hears = []
        for k in range(n):
            earlier = [leader, *ids[:k]]
            first = earlier[int(rng.integers(len(earlier)))]
            h = [first]
            if cross_links and k % 3 == 2:
                other = earlier[int(rng.integers(len(earlier)))]
                if other not in h:
                    h.append(other)
            hears.append(h)
        return hears
    raise ValueError(f"graph {graph!r}: must be one of {', '.join(GRAPHS)}")


def team(
    followers: int,
    control_hz: int = 100,
    seed: int = 1,
    cross_links: bool = True,
    graph: str = "tree",
    formation: str = "wedge",
    spacing_m: float = 0.25,
) -> Scenario:
    """A validated scenario: ``followers`` followers of the paper's robot behind the paper's leader."""
    if followers < 1:
        raise ValueError(f"--followers {followers}: a team needs at least one follower")
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"--spacing-m {spacing_m}: must be a positive distance in metres")
    base = scenario_mod.load("paper-100hz")
    offsets = slots(followers, formation, spacing_m)
    rng = np.random.default_rng([seed, 7])
    leader = base.leader
    lx, ly = leader.initial_pose[:2]
    ids = list(range(1, followers + 1))
    leader = dataclasses.replace(leader, id=followers + 1)
    hears = hearing(ids, leader.id, graph, cross_links, rng)
    jitter = 0.6 * spacing_m
    specs = []
    for fid, offset, h in zip(ids, offsets, hears):
        start = (lx + offset[0] + rng.uniform(-jitter, jitter), ly + offset[1] + rng.uniform(-jitter, jitter), 0.0)
        specs.append(FollowerSpec(fid, start, offset, tuple(h), base.robot))
    rates = dataclasses.replace(base.rates, sensor_hz=control_hz, control_hz=control_hz, share_hz=control_hz)
    s = dataclasses.replace(
        base,
        name=f"team-{followers + 1}",
        description=f"{followers} followers, {formation} formation {spacing_m:g} m apart, {graph} graph",
        source="generated",
        leader=leader,
        followers=tuple(specs),
        rates=rates,
        seed=seed,
    )
    # round trip through the validator: a generated team obeys every rule a file does
    return scenario_mod.parse(tomllib.loads(s.to_toml()), f"team-{followers + 1}")
