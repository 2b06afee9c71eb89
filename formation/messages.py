"""What crosses between robots: the core's three message types (SI units, world frame).

The same objects flow between the in-process simulation's parts and, serialised by
:mod:`formation.net.wire`, between processes. ``step`` counts physics steps (1/physics_hz s) since the
run started.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# SharedState.hops: hops to the leader along usable links (leader 0, its listeners 1, ...), or:
NO_PATH = -1  # the sender has no usable path to the leader (it is braking to a stop)
NO_STATE = -2  # the sender has no sensor sample yet: position and velocity are meaningless


@dataclass
class SensorSample:
    """A robot's own state as its sensors report it, taken at ``step`` (``t_s`` = the same instant)."""

    robot: int
    step: int
    t_s: float
    state: np.ndarray  # x_m, y_m (head point), theta_rad, v_mps, omega_radps


@dataclass
class SharedState:
    """What a robot shares with the robots that hear from it.

    ``step`` is the control step at which it was made and sent; ``t_s`` the instant its content
    refers to (the sensor sample it was computed from), so ``now - t_s`` is the data's true age.
    """

    robot: int
    step: int
    t_s: float
    z: np.ndarray  # head position, m
    vel: np.ndarray  # head velocity, m/s
    u: np.ndarray  # acceleration used in the neighbours' coupling term, m/s^2 (the leader: its u_n)
    S: np.ndarray  # sliding variable (zeros for the leader and for laws without one)
    hops: int = 0


@dataclass
class WheelCommand:
    """A command for one robot, made at control step ``step`` (``t_s`` = the same instant).

    ``mode`` "torque": wheel torques ``tau`` (right, left) in N m (index 0 the right wheel, REP 103).
    ``mode`` "velocity":
    ``velocity`` = (v_mps, omega_radps) for the robot's own motor controller.
    """

    robot: int
    step: int
    t_s: float
    tau: np.ndarray
    mode: str = "torque"
    velocity: tuple[float, float] | None = None
