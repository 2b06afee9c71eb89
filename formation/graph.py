"""Directed communication graph of the team (Section 2.2 of the paper).

Convention of the paper: ``a_ij = 1`` when robot i *hears from* robot j (the edge j -> i).
The leader hears from nobody. Followers are indexed 0..n-2 in the order given; the leader is the
last node, as in the paper where it is robot n.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .config import ScenarioError


@dataclass(frozen=True)
class Graph:
    """Followers, the leader and who hears from whom.

    ``hears[i]`` lists the robot ids follower ``followers[i]`` receives from (the leader's id
    included when it is pinned).
    """

    followers: tuple[int, ...]
    leader: int
    hears: tuple[tuple[int, ...], ...]

    @classmethod
    def from_edges(
        cls, followers: Sequence[int], leader: int, edges: Iterable[tuple[int, int]], where: str = "graph"
    ) -> Graph:
        """Build from (sender, receiver) edges; reject a graph some follower cannot be reached in."""
        followers = tuple(followers)
        heard: dict[int, list[int]] = {f: [] for f in followers}
        for sender, receiver in edges:
            if receiver not in heard:
                raise ScenarioError(f"{where}: edge {sender} -> {receiver}: receiver {receiver} is not a follower")
            if sender != leader and sender not in heard:
                raise ScenarioError(f"{where}: edge {sender} -> {receiver}: sender {sender} is not a robot of the team")
            if sender == receiver:
                raise ScenarioError(f"{where}: edge {sender} -> {receiver}: a robot cannot hear from itself")
            if sender not in heard[receiver]:
                heard[receiver].append(sender)
        graph = cls(followers, leader, tuple(tuple(heard[f]) for f in followers))
        graph.check_reachable(where)
        return graph

    @property
    def ids(self) -> tuple[int, ...]:
        """All robot ids: followers in order, then the leader (the paper's node order)."""
        return (*self.followers, self.leader)

    def index(self, robot: int) -> int:
        return self.ids.index(robot)

    def neighbours(self, follower: int) -> tuple[int, ...]:
        """Followers that ``follower`` hears from (the leader excluded)."""
        return tuple(j for j in self.hears[self.followers.index(follower)] if j != self.leader)

    def pinned(self, follower: int) -> bool:
        """True when ``follower`` hears from the leader (b_i = 1)."""
        return self.leader in self.hears[self.followers.index(follower)]

    def listeners(self, sender: int) -> tuple[int, ...]:
        """Followers that hear from ``sender``."""
        return tuple(f for f, h in zip(self.followers, self.hears) if sender in h)

    def edges(self) -> list[tuple[int, int]]:
        """(sender, receiver) pairs."""
        return [(j, f) for f, h in zip(self.followers, self.hears) for j in h]

    def adjacency(self) -> np.ndarray:
        """The paper's A over all n robots (leader last): A[i, j] = 1 when i hears from j."""
        ids = self.ids
        a = np.zeros((len(ids), len(ids)))
        for i, h in enumerate(self.hears):
            for j in h:
                a[i, ids.index(j)] = 1.0
        return a

    def laplacian(self) -> np.ndarray:
        """L = D - A over all n robots (the paper's printed L)."""
        a = self.adjacency()
        return np.diag(a.sum(axis=1)) - a

    def follower_laplacian(self) -> np.ndarray:
        """L-bar: the Laplacian of the follower sub-graph ((n-1) x (n-1))."""
        a = self.adjacency()[:-1, :-1]
        return np.diag(a.sum(axis=1)) - a

    def pinning(self) -> np.ndarray:
        """B-bar = diag(b_i)."""
        return np.diag(self.adjacency()[:-1, -1])

    def kappa(self, follower: int) -> float:
        """kappa_i = d_i + b_i: the number of robots ``follower`` hears from."""
        return float(len(self.hears[self.followers.index(follower)]))

    def hops_from_leader(self) -> dict[int, int]:
        """Length of the shortest directed path from the leader to each follower (leader: 0)."""
        hops = {self.leader: 0}
        frontier = [self.leader]
        while frontier:
            nxt = []
            for r in frontier:
                for f in self.listeners(r):
                    if f not in hops:
                        hops[f] = hops[r] + 1
                        nxt.append(f)
            frontier = nxt
        return hops

    def check_reachable(self, where: str) -> None:
        """Lemma 2 needs a directed path from the leader to every follower (L-bar + B-bar nonsingular)."""
        reached = {self.leader}
        changed = True
        while changed:
            changed = False
            for f, h in zip(self.followers, self.hears):
                if f not in reached and any(j in reached for j in h):
                    reached.add(f)
                    changed = True
        missing = [f for f in self.followers if f not in reached]
        if missing:
            names = ", ".join(str(m) for m in missing)
            raise ScenarioError(
                f"{where}: no directed path from leader {self.leader} to follower(s) {names}; "
                "L-bar + B-bar is singular and the formation is not defined (check their 'hears' lists)"
            )


def paper_graph() -> Graph:
    """Fig. 2: 1 <- 6 (leader); 2 <- 1; 3 <- 1; 4 <- 2, 4 <- 5; 5 <- 3."""
    return Graph.from_edges([1, 2, 3, 4, 5], 6, [(6, 1), (1, 2), (1, 3), (2, 4), (5, 4), (3, 5)])
