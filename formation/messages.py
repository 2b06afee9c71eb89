"""What crosses between robots: the core's three message types (SI units, world frame).

The same objects flow between the in-process simulation's parts and, serialised by
:mod:`formation.wire`, between processes. ``step`` is the physics step index (an integer count of
1/physics_hz periods since the run started) at which the content was valid; ``t_s`` is the same
instant in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SensorSample:
    """A robot's own state as its sensors report it."""

    robot: int
    step: int
    t_s: float
    state: np.ndarray  # x_m, y_m (head point), theta_rad, v_mps, omega_radps


@dataclass
class SharedState:
    """What a robot shares with the robots that hear from it."""

    robot: int
    step: int  # step of the sensor sample the content was computed from
    t_s: float
    z: np.ndarray  # head position, m
    vel: np.ndarray  # head velocity, m/s
    u: np.ndarray  # acceleration used in the neighbours' coupling term, m/s^2 (the leader: its u_n)
    S: np.ndarray  # sliding variable (zeros for the leader and for laws without one)


@dataclass
class WheelCommand:
    """Wheel torques for one robot, computed from the sensor sample taken at ``step``."""

    robot: int
    step: int
    t_s: float
    tau: np.ndarray  # left, right wheel torque, N m
