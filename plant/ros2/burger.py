"""A TurtleBot3 Burger's own motion control, as the fake robot runs it (pure functions, SI units).

The robot takes body velocity set-points (v in m/s, omega in rad/s) and its firmware runs a first-order
wheel-speed loop: each wheel's rim speed follows its set-point with time constant ``tau_s``. With equal
time constants for both wheels that loop is the same first-order lag on (v, omega), since
(v, omega) is a fixed linear map of the two rim speeds; it is computed in body space here, with the
body acceleration limits of a TurtleBot3's navigation stack applied to the lag's output. Set-points are
clipped to the speed limits and then scaled (keeping the curvature) so that no wheel's rim speed exceeds
``max_yaw_rate * separation / 2``, the rim speed that gives the maximum yaw rate on the spot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class BaseLimits:
    """A differential-drive base's geometry and limits (defaults: TurtleBot3 Burger, ROBOTS.md)."""

    max_speed_mps: float = 0.22
    max_yaw_rate_radps: float = 2.84
    max_accel_mps2: float = 2.5
    max_yaw_accel_radps2: float = 3.2
    wheel_radius_m: float = 0.033
    wheel_separation_m: float = 0.160
    tau_s: float = 0.05  # wheel-speed loop time constant

    @property
    def max_rim_speed_mps(self) -> float:
        return self.max_yaw_rate_radps * self.wheel_separation_m / 2.0


BURGER = BaseLimits()
DEADBAND_MPS = 1e-3
DEADBAND_RADPS = 1e-3


@dataclass
class BaseState:
    """Axle-centre pose in the robot's own odom frame (m, m, rad) and body velocities (m/s, rad/s)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    v: float = 0.0
    omega: float = 0.0


def clip_setpoint(v: float, omega: float, lim: BaseLimits) -> tuple[float, float]:
    """Set-points within the speed limits and the wheels' rim-speed limit (curvature kept)."""
    v = min(max(v, -lim.max_speed_mps), lim.max_speed_mps)
    omega = min(max(omega, -lim.max_yaw_rate_radps), lim.max_yaw_rate_radps)
    half = lim.wheel_separation_m / 2.0
    rim = max(abs(v - omega * half), abs(v + omega * half))
    if rim > lim.max_rim_speed_mps:
        scale = lim.max_rim_speed_mps / rim
        v, omega = v * scale, omega * scale
    return v, omega


def wheel_speeds_radps(v: float, omega: float, lim: BaseLimits) -> tuple[float, float]:
    """(left, right) wheel angular speeds in rad/s for body velocities (REP 103: +omega turns left)."""
    half = lim.wheel_separation_m / 2.0
    return (v - omega * half) / lim.wheel_radius_m, (v + omega * half) / lim.wheel_radius_m


def speed_loop_step(v: float, omega: float, v_sp: float, omega_sp: float, dt: float, lim: BaseLimits):
    """One step of the first-order loop toward already clipped set-points, with acceleration limits.

    The lag is integrated exactly over ``dt`` (so a large ``dt`` never overshoots), then the change is
    limited to ``max_accel * dt`` and ``max_yaw_accel * dt``; within the deadband (1 mm/s, 1 mrad/s)
    of the set-point the speed snaps to it. Returns the new (v, omega)."""
    k = 1.0 - math.exp(-dt / lim.tau_s) if lim.tau_s > 0 else 1.0
    dv = (v_sp - v) * k
    dw = (omega_sp - omega) * k
    dv_max = lim.max_accel_mps2 * dt
    dw_max = lim.max_yaw_accel_radps2 * dt
    dv = min(max(dv, -dv_max), dv_max)
    dw = min(max(dw, -dw_max), dw_max)
    v1, w1 = v + dv, omega + dw
    # A wheel controller's deadband: within it the wheel sits at its set-point (a stop is a stop).
    if abs(v_sp - v1) < DEADBAND_MPS:
        v1 = v_sp
    if abs(omega_sp - w1) < DEADBAND_RADPS:
        w1 = omega_sp
    return v1, w1


def integrate_pose(s: BaseState, v: float, omega: float, dt: float) -> None:
    """Advance the pose of ``s`` by a unicycle at constant (v, omega) over ``dt`` (exact arc)."""
    if abs(omega) < 1e-9:
        s.x += v * dt * math.cos(s.yaw)
        s.y += v * dt * math.sin(s.yaw)
    else:
        yaw1 = s.yaw + omega * dt
        r = v / omega
        s.x += r * (math.sin(yaw1) - math.sin(s.yaw))
        s.y -= r * (math.cos(yaw1) - math.cos(s.yaw))
        s.yaw = yaw1
    s.yaw = math.atan2(math.sin(s.yaw), math.cos(s.yaw))


def step(s: BaseState, v_sp: float, omega_sp: float, dt: float, lim: BaseLimits = BURGER) -> None:
    """One physics step: clip the set-point, run the speed loop, integrate the pose at the mean speeds."""
    v_sp, omega_sp = clip_setpoint(v_sp, omega_sp, lim)
    v1, w1 = speed_loop_step(s.v, s.omega, v_sp, omega_sp, dt, lim)
    integrate_pose(s, 0.5 * (s.v + v1), 0.5 * (s.omega + w1), dt)
    s.v, s.omega = v1, w1
