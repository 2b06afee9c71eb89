"""``formation scenario generate``: a team of any size, for scaling tests and benchmarks.

The followers take slots in a V behind the leader (two per row, rows 0.25 m apart, 0.2 m
either side per row); the graph is a binary tree rooted at the leader (follower k hears from
follower (k-1)//2, follower 0 from the leader), plus, with ``cross_links``, each follower also hears
its row neighbour. Initial positions are the slots displaced by up to 0.15 m (seeded). Everything
else (robot, reference, gains) is the paper's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from formation import scenario as scenario_mod
from formation.scenario import FollowerSpec, Scenario


def team(followers: int, control_hz: int = 100, seed: int = 1, cross_links: bool = True) -> Scenario:
    base = scenario_mod.load("paper-100hz")
    if followers < 1:
        raise ValueError("a team needs at least one follower")
    rng = np.random.default_rng([seed, 7])
    leader = base.leader
    lx, ly = leader.initial_pose[:2]
    ids = list(range(1, followers + 1))
    leader = dataclasses.replace(leader, id=followers + 1)
    specs = []
    for k, fid in enumerate(ids):
        row, side = k // 2 + 1, (1 if k % 2 == 0 else -1)
        offset = (-0.25 * row, side * 0.2 * row)
        hears = [leader.id] if k == 0 else [ids[(k - 1) // 2]]
        if cross_links and k % 2 == 1 and ids[k - 1] not in hears:
            hears.append(ids[k - 1])  # the row neighbour on the other side
        start = (lx + offset[0] + rng.uniform(-0.15, 0.15), ly + offset[1] + rng.uniform(-0.15, 0.15), 0.0)
        specs.append(FollowerSpec(fid, start, offset, tuple(hears), base.robot))
    rates = dataclasses.replace(base.rates, sensor_hz=control_hz, control_hz=control_hz, share_hz=control_hz)
    s = dataclasses.replace(
        base,
        name=f"team-{followers + 1}",
        description=f"{followers} followers in a V, tree graph",
        source="generated",
        leader=leader,
        followers=tuple(specs),
        rates=rates,
        seed=seed,
    )
    # round trip through the validator: a generated team obeys every rule a file does
    import tomllib

    return scenario_mod.parse(tomllib.loads(s.to_toml()), f"team-{followers + 1}")
