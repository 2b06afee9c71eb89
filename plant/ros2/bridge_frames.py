"""Frames of the bridge (pure functions, SI units, REP 103 axes: x forward, y left, yaw counter-clockwise).

A robot's odometry gives its axle centre in its own ``odom`` frame, which is its power-on pose. The
team works in one world frame, at the head point, a distance ``d`` ahead of the axle centre along the
heading. Two ways to the world frame:

- ``odom``: the robot's power-on pose in the world (the scenario's initial pose of its axle centre) is
  the odom frame's origin: world = origin (+) odom (SE(2) composition);
- ``mocap``: a PoseStamped of the axle centre in the world (motion capture) replaces the pose; the body
  velocities still come from the odometry's twist.

Head point kinematics: p_h = p + d (cos th, sin th), and its velocity
v_h = v (cos th, sin th) + d omega (-sin th, cos th). Commands need no inverse: velocity commands
are already body (v, omega).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .bridge_cdr import OdometrySample, Pose3D, PoseSample


class Pose2D(NamedTuple):
    x: float  # m
    y: float  # m
    theta: float  # rad, in (-pi, pi]


class HeadState(NamedTuple):
    """What the bridge reports: time (s, the sample's stamp), the head point (m) and heading (rad) in
    the world frame, and the body velocities (m/s, rad/s)."""

    t_s: float
    x: float
    y: float
    theta: float
    v: float
    omega: float


def wrap_angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (rotation about z) of a unit quaternion; for a planar robot the whole orientation."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def compose(origin: Pose2D, local: Pose2D) -> Pose2D:
    """``origin (+) local``: a pose given in the frame ``origin`` expressed in the parent frame."""
    c, s = math.cos(origin.theta), math.sin(origin.theta)
    return Pose2D(
        origin.x + c * local.x - s * local.y,
        origin.y + s * local.x + c * local.y,
        wrap_angle(origin.theta + local.theta),
    )


def head_point(pose: Pose2D, d: float) -> tuple[float, float]:
    return pose.x + d * math.cos(pose.theta), pose.y + d * math.sin(pose.theta)


def axle_from_head(head: Pose2D, d: float) -> Pose2D:
    """The axle-centre pose whose head point is ``head`` (for an initial pose given at the head point)."""
    return Pose2D(head.x - d * math.cos(head.theta), head.y - d * math.sin(head.theta), head.theta)


def head_velocity(theta: float, v: float, omega: float, d: float) -> tuple[float, float]:
    """World-frame velocity (m/s) of the head point for body velocities (v, omega)."""
    c, s = math.cos(theta), math.sin(theta)
    return v * c - d * omega * s, v * s + d * omega * c


def planar(pose: Pose3D) -> Pose2D:
    """The ground-plane part of a ROS pose: (x, y) and the yaw of its quaternion."""
    return Pose2D(pose.x, pose.y, yaw_from_quaternion(pose.qx, pose.qy, pose.qz, pose.qw))


def odom_pose(sample: OdometrySample) -> Pose2D:
    return planar(sample.pose)


def head_state_from_odom(sample: OdometrySample, origin: Pose2D, d: float) -> HeadState:
    """World-frame head state from odometry, with ``origin`` the odom frame's pose in the world.

    The twist of nav_msgs/Odometry is in the child (body) frame: v = linear.x, omega = angular.z."""
    world = compose(origin, odom_pose(sample))
    hx, hy = head_point(world, d)
    return HeadState(sample.stamp_s, hx, hy, world.theta, sample.vx, sample.wz)


def head_state_from_mocap(pose: PoseSample, v: float, omega: float, d: float) -> HeadState:
    """World-frame head state from a motion-capture pose of the axle centre and the odometry's (v, omega)."""
    world = planar(pose.pose)
    hx, hy = head_point(world, d)
    return HeadState(pose.stamp_s, hx, hy, world.theta, v, omega)
