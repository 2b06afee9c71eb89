"""What a controller sends its robot for a wanted head acceleration, in the robot's command mode.

``torque``: the linearising torques of eq. (12), cut at ``max_torque_Nm`` as the plant cuts them.
``velocity``: body velocity set-points (:mod:`formation.velocity_command`), within the base's limits.
Either way the result says which head acceleration the robot really gets, so the law can be told
(anti-windup) and the neighbours couple to what the robot does.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..messages import WheelCommand
from ..robot import RobotParams, head_acceleration, torques_scalar
from ..velocity_command import velocity_command

_NO_DISTURBANCE = np.zeros(3)


class Actuation(NamedTuple):  # immutable, and several times cheaper to make than a frozen dataclass
    command: WheelCommand
    u_applied: np.ndarray  # head acceleration the command produces (nominal model), m/s^2
    limited: tuple[str, ...]  # the limits that cut u ("torque", or velocity_command.LIMIT_NAMES)


def actuate(
    robot: int, step: int, now_s: float, state: np.ndarray, u: np.ndarray, params: RobotParams, mode: str, h: float
) -> Actuation:
    """The command for head acceleration ``u`` (m/s^2) over the next control period ``h`` (s)."""
    if mode == "velocity":
        vc = velocity_command(state, u, params, h)
        cmd = WheelCommand(robot, step, now_s, np.zeros(2), "velocity", (vc.v_mps, vc.omega_radps))
        return Actuation(cmd, vc.u_applied, vc.limited)
    _x, _y, theta, v, w = state.tolist()
    u_x, u_y = u.tolist()
    tau_r, tau_l = torques_scalar(theta, v, w, u_x, u_y, params)  # floats: numpy costs ~1 us a call
    tau = np.array((tau_r, tau_l))
    limit = params.max_torque_Nm
    if limit < math.inf and (abs(tau_r) > limit or abs(tau_l) > limit):
        tau = np.minimum(np.maximum(tau, -limit), limit)
        applied = head_acceleration(state, tau, _NO_DISTURBANCE, params)
        return Actuation(WheelCommand(robot, step, now_s, tau), applied, ("torque",))
    return Actuation(WheelCommand(robot, step, now_s, tau), u, ())


def rest_command(robot: int, step: int, now_s: float, mode: str) -> WheelCommand:
    """The command of a controller that knows nothing yet: zero torques, or zero velocities."""
    if mode == "velocity":
        return WheelCommand(robot, step, now_s, np.zeros(2), "velocity", (0.0, 0.0))
    return WheelCommand(robot, step, now_s, np.zeros(2))
