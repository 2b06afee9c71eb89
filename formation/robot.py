"""Differential-drive robot model of the paper, eqs. (5)-(14), for the head point.

State vector (5 floats): ``x_m, y_m`` (head point, a distance ``d`` ahead of the axle centre),
``theta_rad`` (heading, counter-clockwise from the world x axis), ``v_mps`` (forward speed of
the axle centre), ``omega_radps`` (yaw rate). Inputs: wheel torques ``(tau_right, tau_left)``
(index 0 the right wheel) in N m. Disturbance ``Delta = (Dx, Dy, Dtheta)`` enters eq. (6) as a
generalised force (N, N, N m).

Reduced dynamics (eq. 8): ``[v', omega'] = Mbar^-1 (Bbar tau - J^T Delta)`` with
``Mbar = diag(m, I - m d^2)`` and ``Bbar = (1/r) [[1, 1], [R, -R]]`` (``Vbar = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .config import require

STATE_SIZE = 5


# The actuator limits a robot may declare (inf: none), in the order the arrays keep them.
LIMITS = (
    "max_torque_Nm",
    "max_speed_mps",
    "max_yaw_rate_radps",
    "max_wheel_speed_mps",
    "max_linear_accel_mps2",
    "max_yaw_accel_radps2",
)


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one robot (Section 4 of the paper gives the defaults).

    The paper prints the inertia as "1.7^-4"; it is read as 1.7e-4 kg m^2.
    """

    head_offset_m: float = 0.04  # d: head point ahead of the wheel axle
    half_width_m: float = 0.0265  # R: half the distance between the wheels
    wheel_radius_m: float = 0.02  # r
    mass_kg: float = 0.032  # m
    inertia_kgm2: float = 1.7e-4  # I, about the vertical axis
    # Each component of Delta_i is uniform in +-this bound, drawn per physics step (N, N, N m).
    disturbance_bound: float = 0.025
    # Wheel torques are saturated at +-this value by the plant; inf means no limit.
    max_torque_Nm: float = math.inf
    # The base's own limits (inf: none). A velocity-commanded robot enforces them itself (set-points
    # clipped, the speed loop's acceleration limited); in torque mode nothing enforces them, and the
    # run's hardware report says how far the motion went beyond them.
    max_speed_mps: float = math.inf  # |v| of the axle centre
    max_yaw_rate_radps: float = math.inf  # |omega|
    max_wheel_speed_mps: float = math.inf  # rim speed of either wheel, |v +- R omega|
    max_linear_accel_mps2: float = math.inf  # |v'|
    max_yaw_accel_radps2: float = math.inf  # |omega'|
    # Time constant of the base's own wheel-speed loop in velocity mode (first-order lag; 0: none).
    speed_loop_time_constant_s: float = 0.02

    INFINITE_OK: ClassVar[tuple[str, ...]] = LIMITS
    LIMIT_KEYS: ClassVar[tuple[str, ...]] = INFINITE_OK

    @property
    def yaw_inertia(self) -> float:
        """I - m d^2 (kg m^2): the yaw entry of Mbar; eq. (12) needs it non-zero."""
        return self.inertia_kgm2 - self.mass_kg * self.head_offset_m**2

    def check(self, where: str) -> None:
        require(
            self.head_offset_m != 0.0 and math.isfinite(self.head_offset_m),
            where,
            "head_offset_m",
            self.head_offset_m,
            "d = 0 makes the head-point linearisation (eq. 12) singular",
        )
        for key in ("half_width_m", "wheel_radius_m", "mass_kg", "inertia_kgm2"):
            value = getattr(self, key)
            require(value > 0.0 and math.isfinite(value), where, key, value, "must be positive and finite")
        require(
            abs(self.yaw_inertia) > 1e-12 * self.inertia_kgm2,
            where,
            "inertia_kgm2",
            self.inertia_kgm2,
            f"I = m d^2 = {self.mass_kg * self.head_offset_m**2:g} makes Mbar singular (eq. 8)",
        )
        require(
            self.disturbance_bound >= 0.0 and math.isfinite(self.disturbance_bound),
            where,
            "disturbance_bound",
            self.disturbance_bound,
            "must be >= 0 and finite",
        )
        for key in self.LIMIT_KEYS:
            value = getattr(self, key)
            require(value > 0.0, where, key, value, "must be > 0 (inf: no limit)")
        tau = self.speed_loop_time_constant_s
        require(tau >= 0.0 and math.isfinite(tau), where, "speed_loop_time_constant_s", tau, "must be >= 0 and finite")


@dataclass(frozen=True)
class ParamArrays:
    """Parameters of several robots stacked as arrays of shape (n,), for batched integration.

    Has the attribute names of :class:`RobotParams`, so the model functions accept either.
    """

    head_offset_m: np.ndarray
    half_width_m: np.ndarray
    wheel_radius_m: np.ndarray
    mass_kg: np.ndarray
    yaw_inertia: np.ndarray
    max_torque_Nm: np.ndarray
    max_speed_mps: np.ndarray
    max_yaw_rate_radps: np.ndarray
    max_wheel_speed_mps: np.ndarray
    max_linear_accel_mps2: np.ndarray
    max_yaw_accel_radps2: np.ndarray
    speed_loop_time_constant_s: np.ndarray

    @classmethod
    def stack(cls, params: list[RobotParams]) -> ParamArrays:
        return cls(
            **{
                name: np.array([getattr(p, name) for p in params], dtype=float)
                for name in (
                    "head_offset_m",
                    "half_width_m",
                    "wheel_radius_m",
                    "mass_kg",
                    "yaw_inertia",
                    *LIMITS,
                    "speed_loop_time_constant_s",
                )
            }
        )


Params = RobotParams | ParamArrays


def head_velocity(state: np.ndarray, d: float | np.ndarray) -> np.ndarray:
    """Head-point velocity (m/s), eq. (9): H(theta) [v, omega]. ``state`` is (5,) or (n, 5)."""
    if state.ndim == 1:  # one robot: scalar math is several times faster than numpy on 2 numbers
        _x, _y, theta, v, w = _floats(state)
        return np.array(head_velocity_scalar(theta, v, w, d))
    c, s = np.cos(state[..., 2]), np.sin(state[..., 2])
    v, w = state[..., 3], state[..., 4]
    return np.stack([c * v - d * s * w, s * v + d * c * w], axis=-1)


def _floats(state: np.ndarray) -> list[float]:
    """One robot's state as Python floats (arithmetic on numpy scalars is several times slower)."""
    return state.tolist() if isinstance(state, np.ndarray) else [float(x) for x in state]


def head_velocity_scalar(theta: float, v: float, w: float, d: float) -> tuple[float, float]:
    """:func:`head_velocity` of one robot on Python floats (m/s)."""
    c, s = math.cos(theta), math.sin(theta)
    return c * v - d * s * w, s * v + d * c * w


def derivative(state: np.ndarray, tau: np.ndarray, delta: np.ndarray, p: Params) -> np.ndarray:
    """Time derivative of the state under torques ``tau`` and disturbance ``delta``, eqs. (5), (8).

    Shapes: state (5,) or (n, 5); tau (.., 2) in N m; delta (.., 3) in (N, N, N m).
    """
    c, s = np.cos(state[..., 2]), np.sin(state[..., 2])
    v, w = state[..., 3], state[..., 4]
    d, r, big_r = p.head_offset_m, p.wheel_radius_m, p.half_width_m
    dx, dy = delta[..., 0], delta[..., 1]
    force = (tau[..., 0] + tau[..., 1]) / r - (c * dx + s * dy)
    moment = big_r * (tau[..., 0] - tau[..., 1]) / r - (d * (c * dy - s * dx) + delta[..., 2])
    out = np.empty(np.broadcast_shapes(state.shape, (5,)))  # filled column by column: cheaper than stack
    out[..., 0] = c * v - d * s * w
    out[..., 1] = s * v + d * c * w
    out[..., 2] = w
    out[..., 3] = force / p.mass_kg
    out[..., 4] = moment / p.yaw_inertia
    return out


def rk4_step(state: np.ndarray, tau: np.ndarray, delta: np.ndarray, p: Params, h: float) -> np.ndarray:
    """One classical Runge-Kutta step of ``h`` seconds, torques and disturbance held constant."""
    k1 = derivative(state, tau, delta, p)
    k2 = derivative(state + (0.5 * h) * k1, tau, delta, p)
    k3 = derivative(state + (0.5 * h) * k2, tau, delta, p)
    k4 = derivative(state + h * k3, tau, delta, p)
    return state + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def _rates(
    theta: float, v: float, w: float, push: float, turn: float, dist: tuple[float, float, float], p: tuple
) -> tuple[float, float, float, float, float]:
    """:func:`derivative` of one robot on Python floats (``push``, ``turn``: the torque terms, ``p``:
    :func:`scalar_params`). The same operations in the same order as the array version, so the
    results are the same to the bit (IEEE arithmetic; math.sin/cos agree with numpy's here)."""
    d, m, yaw = p[0], p[3], p[4]
    dx, dy, dz = dist
    c, s = math.cos(theta), math.sin(theta)
    force = push - (c * dx + s * dy)
    moment = turn - (d * (c * dy - s * dx) + dz)
    return c * v - d * s * w, s * v + d * c * w, w, force / m, moment / yaw


def scalar_params(p: RobotParams) -> tuple[float, float, float, float, float]:
    """(d, r, R, m, I - m d^2) of one robot, the constants :func:`rk4_step_scalar` reads."""
    return p.head_offset_m, p.wheel_radius_m, p.half_width_m, p.mass_kg, p.yaw_inertia


def rk4_step_scalar(
    state: list[float], tau: list[float], dist: list[float], p: tuple[float, ...], h: float
) -> list[float]:
    """:func:`rk4_step` of one robot on Python floats (``p``: :func:`scalar_params`), bit-identical to it.

    For a few robots this is several times cheaper than the array version, whose cost is one numpy
    call (~1 us) per operation whatever the number of robots. The derivative does not depend on the
    position, so the intermediate stages carry (theta, v, omega) only.
    """
    x, y, th, v, w = state
    r, big_r = p[1], p[2]
    push = (tau[0] + tau[1]) / r
    turn = big_r * (tau[0] - tau[1]) / r
    half = 0.5 * h
    k1 = _rates(th, v, w, push, turn, dist, p)
    k2 = _rates(th + half * k1[2], v + half * k1[3], w + half * k1[4], push, turn, dist, p)
    k3 = _rates(th + half * k2[2], v + half * k2[3], w + half * k2[4], push, turn, dist, p)
    k4 = _rates(th + h * k3[2], v + h * k3[3], w + h * k3[4], push, turn, dist, p)
    sixth = h / 6.0
    return [
        x + sixth * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
        y + sixth * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
        th + sixth * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
        v + sixth * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
        w + sixth * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
    ]


def rk4_steps_scalar(
    state: list[float], tau: list[float], dists: list[list[float]], p: tuple[float, ...], h: float
) -> list[float]:
    """:func:`rk4_step_scalar` applied once per disturbance of ``dists`` (torques held), bit-identical to it."""
    rows = [list(state)]
    rk4_block(rows, [tau], [dists], 0, len(dists), [p], h)
    return rows[0]


def rk4_block(states, taus, blocks, pos: int, n: int, params, h: float) -> None:
    """``n`` RK4 steps of ``h`` s for every robot row ``k``, torques held, in place on ``states``.

    ``states[k]``: x, y (m), theta (rad), v (m/s), omega (rad/s), overwritten; ``taus[k]``: wheel
    torques (N m, index 0 the right wheel); ``blocks[k][pos : pos + n]``: the disturbances of the
    steps; ``params[k]``: :func:`scalar_params`. Lists of Python floats here (the plant's scalar
    physics), or the same as numpy arrays when compiled by Numba
    (:mod:`formation.compiled_physics`): this one source serves both, so both give the same bits.

    :func:`rk4_step_scalar`'s operations in the same order, with the stages written out (no call
    per stage, the robot's constants read once), so the same bits as it and as :func:`rk4_step`.
    A non-finite theta is the one difference: Python's ``math.cos`` raises, compiled code gives NaN
    (the plant's state checks stop a run long before).
    """
    cos, sin = math.cos, math.sin
    half = 0.5 * h
    sixth = h / 6.0
    for k in range(len(states)):
        row = states[k]
        x, y, th, v, w = row
        d, r, big_r, m, yaw = params[k]
        tau_r, tau_l = taus[k]
        push = (tau_r + tau_l) / r
        turn = big_r * (tau_r - tau_l) / r
        for dx, dy, dz in blocks[k][pos : pos + n]:
            c, s = cos(th), sin(th)
            a0 = c * v - d * s * w
            a1 = s * v + d * c * w
            a3 = (push - (c * dx + s * dy)) / m
            a4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            th2, v2, w2 = th + half * w, v + half * a3, w + half * a4
            c, s = cos(th2), sin(th2)
            b0 = c * v2 - d * s * w2
            b1 = s * v2 + d * c * w2
            b3 = (push - (c * dx + s * dy)) / m
            b4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            th3, v3, w3 = th + half * w2, v + half * b3, w + half * b4
            c, s = cos(th3), sin(th3)
            c0 = c * v3 - d * s * w3
            c1 = s * v3 + d * c * w3
            c3 = (push - (c * dx + s * dy)) / m
            c4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            th4, v4, w4 = th + h * w3, v + h * c3, w + h * c4
            c, s = cos(th4), sin(th4)
            d0 = c * v4 - d * s * w4
            d1 = s * v4 + d * c * w4
            d3 = (push - (c * dx + s * dy)) / m
            d4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            x = x + sixth * (a0 + 2.0 * (b0 + c0) + d0)
            y = y + sixth * (a1 + 2.0 * (b1 + c1) + d1)
            th = th + sixth * (w + 2.0 * (w2 + w3) + w4)
            v = v + sixth * (a3 + 2.0 * (b3 + c3) + d3)
            w = w + sixth * (a4 + 2.0 * (b4 + c4) + d4)
        row[0], row[1], row[2], row[3], row[4] = x, y, th, v, w


def _sigma(state: np.ndarray, d: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """cos, sin and the velocity-product terms sigma_1, sigma_2 of eq. (11)."""
    c, s = np.cos(state[..., 2]), np.sin(state[..., 2])
    v, w = state[..., 3], state[..., 4]
    return c, s, -v * w * s - d * w * w * c, v * w * c - d * w * w * s


def head_acceleration(state: np.ndarray, tau: np.ndarray, delta: np.ndarray, p: Params) -> np.ndarray:
    """Head-point acceleration (m/s^2) produced by ``tau`` and ``delta``, eq. (10)."""
    dx = derivative(state, tau, delta, p)
    c, s, s1, s2 = _sigma(state, p.head_offset_m)
    d = p.head_offset_m
    return np.stack([c * dx[..., 3] - d * s * dx[..., 4] + s1, s * dx[..., 3] + d * c * dx[..., 4] + s2], axis=-1)


def torques_for_acceleration(state: np.ndarray, u: np.ndarray, p: RobotParams) -> np.ndarray:
    """Wheel torques (N m) of one robot that give head acceleration ``u`` (m/s^2), eq. (12).

    Closed form of (H Mbar^-1 Bbar)^-1 (u - sigma), disturbance-free: with ``w = u - sigma``,
    ``a_v = cos w1 + sin w2``, ``a_w = (-sin w1 + cos w2) / d`` and
    ``tau_r,l = (r/2) [m a_v +- (I - m d^2) a_w / R]`` (index 0 the right wheel).
    """
    _x, _y, theta, v, w = _floats(state)
    return np.array(torques_scalar(theta, v, w, float(u[0]), float(u[1]), p))


def torques_scalar(theta: float, v: float, w: float, u_x: float, u_y: float, p: RobotParams) -> tuple[float, float]:
    """:func:`torques_for_acceleration` on Python floats: (tau_right, tau_left) in N m."""
    c, s = math.cos(theta), math.sin(theta)
    d = p.head_offset_m
    w1 = u_x - (-v * w * s - d * w * w * c)
    w2 = u_y - (v * w * c - d * w * w * s)
    a_v = c * w1 + s * w2
    a_w = (c * w2 - s * w1) / d
    common = p.mass_kg * a_v
    diff = p.yaw_inertia * a_w / p.half_width_m
    half_r = 0.5 * p.wheel_radius_m
    return half_r * (common + diff), half_r * (common - diff)
