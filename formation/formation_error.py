"""Formation error e_i (row i of eq. 16) from what follower i may know, and E(t) from ground truth.

Row i of the vector form (16) is authoritative:
    e_i = sum_j a_ij [(z_i - f_i) - (z_j - f_j)] + b_i (z_i - z_n - f_i)
(the local formula printed after (16) drops f_i from the leader term; taken literally follower 1
would collapse onto the leader). Offsets f_i are relative to the leader.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .scenario import Scenario


def local_formation_error(
    z_i: np.ndarray,
    v_i: np.ndarray,
    f_i: np.ndarray,
    neighbours: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    leader: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """(e_i, e_i') in m and m/s from own position/velocity and the neighbours' (z_j, v_j, f_j).

    ``leader`` is (z_n, v_n) when follower i is pinned (b_i = 1), else None.
    """
    # per axis on Python floats: the same sums in the same order, without ~1 us per numpy call
    zx, zy = z_i.tolist()
    vx, vy = v_i.tolist()
    fx, fy = f_i.tolist()
    ex = ey = edx = edy = 0.0
    for z_j, v_j, f_j in neighbours:
        zjx, zjy = z_j.tolist()
        vjx, vjy = v_j.tolist()
        fjx, fjy = f_j.tolist()
        ex += (zx - fx) - (zjx - fjx)
        ey += (zy - fy) - (zjy - fjy)
        edx += vx - vjx
        edy += vy - vjy
    if leader is not None:
        (znx, zny), (vnx, vny) = leader[0].tolist(), leader[1].tolist()
        ex += zx - znx - fx
        ey += zy - zny - fy
        edx += vx - vnx
        edy += vy - vny
    return np.array((ex, ey)), np.array((edx, edy))


class FormationGeometry:
    """The global form of eq. (16) for a scenario: e = ((L+B) x I2)(z - f) - (B 1 x I2) z_n."""

    def __init__(self, scenario: Scenario):
        g = scenario.graph
        self.lb = g.follower_laplacian() + g.pinning()
        self.b = np.diag(g.pinning())
        self.offsets = np.array([f.offset_m for f in scenario.followers])
        self.follower_rows = [scenario.robot_ids.index(f.id) for f in scenario.followers]
        self.leader_row = scenario.robot_ids.index(scenario.leader.id)

    def errors(self, positions: np.ndarray) -> np.ndarray:
        """Per-follower e_i (followers, 2) from head positions (..., robots, 2) in scenario order."""
        z = positions[..., self.follower_rows, :] - self.offsets
        zn = positions[..., self.leader_row, :]
        return np.einsum("ij,...jk->...ik", self.lb, z) - self.b[:, None] * zn[..., None, :]
