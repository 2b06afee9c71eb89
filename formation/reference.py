"""The leader's reference trajectory (Section 4) and the law that drives the leader robot along it.

Reference velocity: v_x = vx_mps, v_y = vy_amplitude_mps cos(vy_angular_rate_radps t), starting at
the leader's initial head position. The leader is a robot of the same model as the followers; it
tracks the reference with a PD law plus the reference acceleration as feed-forward, and shares its
state and its commanded head acceleration u_n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import require


@dataclass(frozen=True)
class SinusoidReference:
    """Head-point reference: constant x speed, cosine y speed (the paper's leader motion)."""

    vx_mps: float = 0.25
    vy_amplitude_mps: float = 0.05
    vy_angular_rate_radps: float = 0.25 * math.pi

    def check(self, where: str) -> None:
        require(
            self.vy_angular_rate_radps > 0, where, "vy_angular_rate_radps", self.vy_angular_rate_radps, "must be > 0"
        )

    def at(self, t: float, start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s) and acceleration (m/s^2) at time ``t`` (s)."""
        w = self.vy_angular_rate_radps
        a = self.vy_amplitude_mps
        pos = start + np.array([self.vx_mps * t, a / w * math.sin(w * t)])
        vel = np.array([self.vx_mps, a * math.cos(w * t)])
        acc = np.array([0.0, -a * w * math.sin(w * t)])
        return pos, vel, acc


@dataclass(frozen=True)
class TrackingGains:
    """PD gains of the leader's own tracking law (not in the paper, which gives no leader law)."""

    k_p: float = 16.0  # 1/s^2
    k_d: float = 8.0  # 1/s

    def check(self, where: str) -> None:
        require(self.k_p > 0, where, "k_p", self.k_p, "must be > 0")
        require(self.k_d > 0, where, "k_d", self.k_d, "must be > 0")


def leader_acceleration(
    t: float, z: np.ndarray, v: np.ndarray, start: np.ndarray, ref: SinusoidReference, gains: TrackingGains
) -> np.ndarray:
    """Head acceleration (m/s^2) the leader commands at time ``t`` from its own position and velocity.

    Per axis on Python floats: the operations of ``acc + k_p (pos - z) + k_d (vel - v)`` with
    :meth:`SinusoidReference.at` in the same order, so the same bits without ~1 us per numpy call.
    """
    w, a = ref.vy_angular_rate_radps, ref.vy_amplitude_mps
    start_x, start_y = start.tolist()
    z_x, z_y = z.tolist()
    v_x, v_y = v.tolist()
    wt = w * t
    pos_x, pos_y = start_x + ref.vx_mps * t, start_y + a / w * math.sin(wt)
    vel_x, vel_y = ref.vx_mps, a * math.cos(wt)
    acc_x, acc_y = 0.0, -a * w * math.sin(wt)
    k_p, k_d = gains.k_p, gains.k_d
    u_x = acc_x + k_p * (pos_x - z_x) + k_d * (vel_x - v_x)
    u_y = acc_y + k_p * (pos_y - z_y) + k_d * (vel_y - v_y)
    return np.array((u_x, u_y))
