"""Communication graph: the paper's matrices, kappa, and rejection of unreachable followers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from formation.config import ScenarioError
from formation.graph import Graph, paper_graph

# Section 4 of the paper, printed matrices (followers 1..5, leader 6 last)
PAPER_L = np.array(
    [
        [1, 0, 0, 0, 0, -1],
        [-1, 1, 0, 0, 0, 0],
        [-1, 0, 1, 0, 0, 0],
        [0, -1, 0, 2, -1, 0],
        [0, 0, -1, 0, 1, 0],
        [0, 0, 0, 0, 0, 0],
    ],
    dtype=float,
)
PAPER_A = np.array(
    [
        [0, 0, 0, 0, 0, 1],
        [1, 0, 0, 0, 0, 0],
        [1, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 1, 0],
        [0, 0, 1, 0, 0, 0],
        [0, 0, 0, 0, 0, 0],
    ],
    dtype=float,
)


def test_paper_graph_reproduces_printed_laplacian_and_adjacency():
    g = paper_graph()
    assert g.ids == (1, 2, 3, 4, 5, 6)
    assert np.array_equal(g.laplacian(), PAPER_L)
    assert np.array_equal(g.adjacency(), PAPER_A)


def test_paper_graph_follower_blocks():
    g = paper_graph()
    assert np.array_equal(g.follower_laplacian(), PAPER_L[:5, :5] - np.diag(PAPER_A[:5, 5]))
    assert np.array_equal(g.pinning(), np.diag([1.0, 0, 0, 0, 0]))
    lb = g.follower_laplacian() + g.pinning()
    assert np.array_equal(lb, PAPER_L[:5, :5])
    assert np.linalg.matrix_rank(lb) == 5
    assert abs(np.linalg.det(lb)) == pytest.approx(2.0)
    np.testing.assert_allclose(g.laplacian() @ np.ones(6), 0.0)


def test_paper_graph_kappa_neighbours_pinning():
    g = paper_graph()
    assert [g.kappa(f) for f in g.followers] == [1.0, 1.0, 1.0, 2.0, 1.0]
    assert [g.pinned(f) for f in g.followers] == [True, False, False, False, False]
    assert g.neighbours(1) == ()
    assert set(g.neighbours(4)) == {2, 5}
    assert set(g.listeners(1)) == {2, 3}
    assert g.listeners(6) == (1,)
    assert sorted(g.edges()) == sorted([(6, 1), (1, 2), (1, 3), (2, 4), (5, 4), (3, 5)])


def test_kappa_counts_leader_and_followers():
    g = Graph.from_edges([1, 2, 3], 9, [(9, 1), (9, 2), (1, 2), (3, 2), (2, 3)])
    assert g.kappa(1) == 1.0 and g.kappa(2) == 3.0 and g.kappa(3) == 1.0
    assert g.pinned(2) and not g.pinned(3)
    assert np.array_equal(np.diag(g.follower_laplacian() + g.pinning()), [1.0, 3.0, 1.0])


def test_unreachable_followers_are_named():
    # 1 <- leader 4; 2 <-> 3 is a cycle that nobody reachable feeds
    with pytest.raises(ScenarioError) as info:
        Graph.from_edges([1, 2, 3], 4, [(4, 1), (3, 2), (2, 3)], where="team.toml: followers")
    msg = str(info.value)
    assert msg.startswith("team.toml: followers")
    assert "follower(s) 2, 3;" in msg
    assert "leader 4" in msg


def test_cycle_fed_by_the_leader_is_accepted_and_nonsingular():
    g = Graph.from_edges([1, 2, 3], 4, [(4, 1), (3, 2), (2, 3), (1, 3)])
    assert np.linalg.matrix_rank(g.follower_laplacian() + g.pinning()) == 3


@pytest.mark.parametrize(
    "edges, text",
    [
        ([(4, 1), (2, 2)], "cannot hear from itself"),
        ([(4, 1), (7, 2)], "sender 7 is not a robot"),
        ([(4, 1), (1, 4)], "receiver 4 is not a follower"),
    ],
)
def test_bad_edges_are_rejected(edges, text):
    with pytest.raises(ScenarioError, match=text):
        Graph.from_edges([1, 2], 4, edges)


def test_reachability_check_agrees_with_lemma_2_on_random_graphs():
    # L-bar + B-bar nonsingular  <=>  every follower has a directed path from the leader
    rng = np.random.default_rng(20)
    followers, leader = [1, 2, 3, 4, 5], 6
    possible = [(s, r) for s, r in itertools.product([*followers, leader], followers) if s != r]
    accepted = rejected = 0
    for _ in range(300):
        edges = [e for e in possible if rng.random() < 0.25]
        try:
            g = Graph.from_edges(followers, leader, edges)
        except ScenarioError:
            rejected += 1
            heard = {f: [s for s, r in edges if r == f] for f in followers}
            g = Graph(tuple(followers), leader, tuple(tuple(heard[f]) for f in followers))
            singular = True
        else:
            accepted += 1
            singular = False
        rank = np.linalg.matrix_rank(g.follower_laplacian() + g.pinning())
        assert (rank < 5) == singular, edges
    assert accepted > 20 and rejected > 20
