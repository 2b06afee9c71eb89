"""Generated teams: every graph and formation is valid for any size, and has the shape it says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.tools.experiments.scenario_gen import FORMATIONS, GRAPHS, slots, team


@pytest.mark.parametrize("graph", GRAPHS)
@pytest.mark.parametrize("formation", FORMATIONS)
@pytest.mark.parametrize("n", [1, 2, 7, 100])
def test_every_graph_and_formation_is_a_valid_team_of_any_size(graph, formation, n):
    s = team(n, graph=graph, formation=formation, spacing_m=0.4)
    assert len(s.followers) == n
    hops = s.graph.hops_from_leader()
    assert all(hops[f.id] >= 1 for f in s.followers)  # reachable from the leader
    offsets = {f.offset_m for f in s.followers}
    assert len(offsets) == n  # distinct slots
    poses = {f.initial_pose for f in s.followers}
    assert len(poses) == n


def test_chain_and_ring_have_the_depth_and_cycle_they_say():
    chain = team(6, graph="chain")
    assert max(chain.graph.hops_from_leader()[f.id] for f in chain.followers) == 6
    ring = team(6, graph="ring")
    first = ring.followers[0]
    assert set(first.hears) == {ring.leader.id, ring.followers[-1].id}


def test_spacing_is_the_distance_between_neighbouring_slots():
    for formation in ("line", "grid"):
        pts = np.array(slots(9, formation, 0.5))
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(9) * 1e9
        assert d.min() == pytest.approx(0.5)
    ring = np.array(slots(40, "circle", 0.3))
    chord = np.linalg.norm(ring[1] - ring[0])
    assert chord == pytest.approx(0.3, rel=0.01)
    assert np.linalg.norm(ring, axis=1) == pytest.approx(40 * 0.3 / (2 * math.pi))


def test_the_default_team_is_the_original_generators():
    s = team(5)
    # binary tree from the leader (6), each second follower also hearing its row neighbour
    assert [f.hears for f in s.followers] == [(6,), (1,), (1,), (2, 3), (2,)]
    assert [f.offset_m for f in s.followers][:2] == [(-0.25, 0.2), (-0.25, -0.2)]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"graph": "star"}, "graph 'star'"),
        ({"formation": "blob"}, "formation 'blob'"),
        ({"spacing_m": 0.0}, "--spacing-m 0.0"),
        ({"spacing_m": math.inf}, "--spacing-m inf"),
    ],
)
def test_bad_choices_are_refused_with_the_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        team(4, **kwargs)
