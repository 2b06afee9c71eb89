"""Velocity commands: a law's head-point acceleration turned into body velocity set-points (v, omega).

Pure functions, SI units. Used by the agents (FollowerCore, LeaderCore) to make ``mode = "velocity"``
commands, and by the plant emulator for the base they command, so both sides share one model of it.

The base (what a TurtleBot-class robot's firmware does with ``cmd_vel``):

- set-points are clipped to ``max_speed_mps`` and ``max_yaw_rate_radps``, then scaled together
  (curvature kept) so that neither wheel's rim speed ``|v +- R omega|`` exceeds ``max_wheel_speed_mps``;
- each body velocity follows its held set-point through a first-order lag of time constant
  ``speed_loop_time_constant_s`` (tau), its rate limited to ``max_linear_accel_mps2`` and
  ``max_yaw_accel_radps2``: ``x' = clip((x_sp - x) / tau, -A, A)`` (tau = 0: a ramp at A); the
  rim-speed limit holds along the way (:func:`rim_limited`).

The conversion, per control period h:

1. body accelerations from the head point's kinematics, ``z = axle + d (cos th, sin th)``:
   ``[v', d omega'] = R(th)^T u + [d omega^2, -omega v]``;
2. the increments ``a h`` are limited by the acceleration limits and by the speed limits at the end
   of the period (each channel clipped: the exact Euclidean projection of the head acceleration onto
   that box, in the coordinates (v', d omega')); a target beyond the wheels' rim speed is scaled
   back as the base would scale it;
3. each increment is turned into a set-point by inverting the lag over h exactly: the set-point is
   ahead of the measured velocity by about ``(tau + h/2) a`` (``h / (1 - exp(-h/tau)) a``), more when
   the rate limit binds, so that the velocity has moved by ``a h`` when the next command comes;
4. the set-point is clipped as the base clips it, and the head acceleration it really produces
   (``u_applied``) is computed from the lag's response: a law told ``u_applied != u`` can stop its
   integrators from winding up (``FormationLaw.actuator_limited``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

# relative tolerance under which a limited quantity counts as "not limited" (float round-off)
_TOL = 1e-9


class BaseParams(Protocol):
    """The fields of :class:`formation.robot.RobotParams` this module reads."""

    head_offset_m: float
    half_width_m: float
    max_speed_mps: float
    max_yaw_rate_radps: float
    max_wheel_speed_mps: float
    max_linear_accel_mps2: float
    max_yaw_accel_radps2: float
    speed_loop_time_constant_s: float


@dataclass(frozen=True)
class VelocityCommand:
    """Set-points for the base, and what they achieve over the control period."""

    v_mps: float
    omega_radps: float
    u_applied: np.ndarray  # head acceleration (m/s^2, world frame) the set-points produce over h
    limited: tuple[str, ...]  # the limits that cut the wanted acceleration ("" none); see LIMIT_NAMES


LIMIT_NAMES = ("linear_accel", "yaw_accel", "speed", "yaw_rate", "wheel_speed")


def clip_setpoint(v: float, omega: float, p: BaseParams) -> tuple[float, float]:
    """The set-points the base really uses: speed limits, then the wheels' rim speed (curvature kept)."""
    v = min(max(v, -p.max_speed_mps), p.max_speed_mps)
    omega = min(max(omega, -p.max_yaw_rate_radps), p.max_yaw_rate_radps)
    return clip_rim(v, omega, p)


def clip_rim(v: float, omega: float, p: BaseParams) -> tuple[float, float]:
    """(v, omega) scaled down together (curvature kept) so that no wheel's rim speed exceeds its limit.

    The base applies it to its speed loop's reference too: the two channels lag at different rates
    (different acceleration limits), and between two set-points within the limit the faster wheel
    would otherwise go beyond its own.
    """
    rim = abs(v) + abs(omega) * p.half_width_m  # the faster wheel's rim speed
    if rim > p.max_wheel_speed_mps:
        scale = p.max_wheel_speed_mps / rim
        v, omega = v * scale, omega * scale
    return v, omega


def rim_limited(v0: float, w0: float, v1: float, w1: float, p: BaseParams, h: float) -> tuple[float, float]:
    """The base's speed-loop step (v0, w0) -> (v1, w1) of ``h`` s, held to the wheels' rim-speed limit.

    Both end points of a set-point change may be within the limit while the path between them is not
    (the channels lag at different rates). The wheel limit then holds back the channel that is
    growing (never below what its own deceleration limit allows), as a saturating wheel does.
    """
    rim = abs(v1) + abs(w1) * p.half_width_m
    if rim <= p.max_wheel_speed_mps:
        return v1, w1
    grew_v, grew_w = abs(v1) > abs(v0), abs(w1) > abs(w0)
    if grew_v and not grew_w:
        room = max(p.max_wheel_speed_mps - abs(w1) * p.half_width_m, abs(v0) - p.max_linear_accel_mps2 * h, 0.0)
        return math.copysign(min(abs(v1), room), v1), w1
    if grew_w and not grew_v:
        room = max((p.max_wheel_speed_mps - abs(v1)) / p.half_width_m, abs(w0) - p.max_yaw_accel_radps2 * h, 0.0)
        return v1, math.copysign(min(abs(w1), room), w1)
    return clip_rim(v1, w1, p)


def lag_increment(gap: float, tau: float, accel_max: float, h: float) -> float:
    """How far the base's velocity moves in ``h`` s toward a set-point ``gap`` ahead of it.

    Exact solution of ``x' = clip((x_sp - x) / tau, -A, A)`` with the set-point held.
    """
    if gap < 0.0:
        return -lag_increment(-gap, tau, accel_max, h)
    if tau <= 0.0:
        return min(gap, accel_max * h)
    decay = -math.expm1(-h / tau)  # 1 - exp(-h / tau)
    if gap <= accel_max * tau:  # the lag alone (also accel_max = inf)
        return gap * decay
    ramp_s = (gap - accel_max * tau) / accel_max  # at the rate limit until the gap is A tau
    if ramp_s >= h:
        return accel_max * h
    return accel_max * ramp_s - accel_max * tau * math.expm1(-(h - ramp_s) / tau)


def lag_setpoint_gap(increment: float, tau: float, accel_max: float, h: float) -> float:
    """The set-point gap that makes :func:`lag_increment` equal ``increment`` (|increment| <= A h)."""
    if increment < 0.0:
        return -lag_setpoint_gap(-increment, tau, accel_max, h)
    if tau <= 0.0:
        return increment
    decay = -math.expm1(-h / tau)
    if increment <= accel_max * tau * decay:  # the lag alone (also accel_max = inf)
        return increment / decay
    if increment >= accel_max * h:
        return accel_max * (h + tau)
    # A t1 + A tau (1 - exp(-(h - t1)/tau)) = increment, increasing in t1 on [0, h]: bisection
    lo, hi = 0.0, h
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if accel_max * mid - accel_max * tau * math.expm1(-(h - mid) / tau) < increment:
            lo = mid
        else:
            hi = mid
    return accel_max * (0.5 * (lo + hi) + tau)


def body_acceleration(state: np.ndarray, u: np.ndarray, d: float) -> tuple[float, float]:
    """(v', omega') in m/s^2 and rad/s^2 that give head acceleration ``u`` (world frame)."""
    c, s = math.cos(state[2]), math.sin(state[2])
    v, w = float(state[3]), float(state[4])
    along = c * u[0] + s * u[1] + d * w * w
    across = -s * u[0] + c * u[1] - w * v
    return along, across / d


def head_acceleration(state: np.ndarray, a_v: float, a_w: float, d: float) -> np.ndarray:
    """Head acceleration (m/s^2, world frame) of body accelerations (v', omega'): the inverse."""
    c, s = math.cos(state[2]), math.sin(state[2])
    v, w = float(state[3]), float(state[4])
    along = a_v - d * w * w
    across = d * a_w + w * v
    return np.array([c * along - s * across, s * along + c * across])


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def velocity_command(state: np.ndarray, u: np.ndarray, p: BaseParams, h: float) -> VelocityCommand:
    """Set-points (v, omega) for head acceleration ``u`` over the next ``h`` s, within the base's limits.

    ``state`` is the sensed (x, y, theta, v, omega); the base is assumed to start the period at the
    sensed velocities.
    """
    d = p.head_offset_m
    tau = p.speed_loop_time_constant_s
    v, w = float(state[3]), float(state[4])
    a_v, a_w = body_acceleration(state, u, d)
    limited: list[str] = []

    def cut(name: str, wanted: float, lo: float, hi: float) -> float:
        got = _clip(wanted, lo, hi)
        if abs(got - wanted) > _TOL * (1.0 + abs(wanted)):
            limited.append(name)
        return got

    # 2. acceleration limits, then the speed limits at the end of the period (both boxes per channel);
    # a robot already beyond a speed limit (a disturbance) is asked only to come back within it
    v_hi, v_lo = (p.max_speed_mps - v) / h, (-p.max_speed_mps - v) / h
    w_hi, w_lo = (p.max_yaw_rate_radps - w) / h, (-p.max_yaw_rate_radps - w) / h
    a_v = cut("linear_accel", a_v, -p.max_linear_accel_mps2, p.max_linear_accel_mps2)
    a_w = cut("yaw_accel", a_w, -p.max_yaw_accel_radps2, p.max_yaw_accel_radps2)
    a_v = cut("speed", a_v, min(v_lo, 0.0), max(v_hi, 0.0))
    a_w = cut("yaw_rate", a_w, min(w_lo, 0.0), max(w_hi, 0.0))
    v_end, w_end = v + a_v * h, w + a_w * h
    rim = abs(v_end) + abs(w_end) * p.half_width_m
    if rim > p.max_wheel_speed_mps * (1.0 + _TOL):
        limited.append("wheel_speed")
        scale = p.max_wheel_speed_mps / rim
        a_v = _clip((v_end * scale - v) / h, -p.max_linear_accel_mps2, p.max_linear_accel_mps2)
        a_w = _clip((w_end * scale - w) / h, -p.max_yaw_accel_radps2, p.max_yaw_accel_radps2)

    # 3. set-points that move the lagging base by a h over the period
    v_sp = v + lag_setpoint_gap(a_v * h, tau, p.max_linear_accel_mps2, h)
    w_sp = w + lag_setpoint_gap(a_w * h, tau, p.max_yaw_accel_radps2, h)

    # 4. as the base clips them, and what they really do over h
    # (near a speed limit the set-point, ahead of the target, is clipped: the lag then approaches the
    # limit exponentially, more slowly than asked)
    v_raw, w_raw = v_sp, w_sp
    v_sp, w_sp = clip_setpoint(v_raw, w_raw, p)
    if (v_sp, w_sp) != (v_raw, w_raw):
        for name, hit in (
            ("speed", abs(v_raw) > p.max_speed_mps),
            ("yaw_rate", abs(w_raw) > p.max_yaw_rate_radps),
            ("wheel_speed", abs(v_sp) < p.max_speed_mps and abs(w_sp) < p.max_yaw_rate_radps),
        ):
            if hit and name not in limited:
                limited.append(name)
    real_v = lag_increment(v_sp - v, tau, p.max_linear_accel_mps2, h) / h
    real_w = lag_increment(w_sp - w, tau, p.max_yaw_accel_radps2, h) / h
    u_applied = head_acceleration(state, real_v, real_w, d) if limited else np.array(u, dtype=float)
    return VelocityCommand(v_sp, w_sp, u_applied, tuple(limited))
