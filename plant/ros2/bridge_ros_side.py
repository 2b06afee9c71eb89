"""The ROS-side half of the ROS 2 bridge: one :class:`Ros2RobotLink` per robot.

A link is a ROS 2 node ``formation_bridge`` in the robot's namespace (its own liveliness tokens, laid
out by :mod:`.node`) that subscribes ``odom`` (nav_msgs/Odometry) and, with ``pose_source="mocap"``, a
PoseStamped topic, and publishes ``cmd_vel`` (Twist or TwistStamped). It decodes and encodes with the
bridge's own codec (:mod:`.bridge_cdr`) and converts to the team's world frame at the head point
(:mod:`.bridge_frames`). Malformed samples are counted and dropped, never raised.

The team side of the bridge (the project's wire contract) is to be written on top of this interface:

- ``latest_state() -> HeadState | None``: (t_s, x, y, theta, v, omega) in the world frame at the head
  point, t_s being the stamp of the sample (robot's clock, s since the epoch), or None before any;
- ``age_s(now_s)``: how old the latest state is, for staleness checks (a robot whose odom stops);
- ``send_velocity(v, omega)``: one cmd_vel (body m/s, rad/s; the robot applies its own limits);
- ``brake()``: one zero twist (call it at the command rate to hold the robot; the robot also stops by
  itself when cmd_vel goes silent for its timeout);
- ``counters``: odom / mocap received and malformed, commands sent; ``close()``.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from . import bridge_cdr, bridge_frames, rmw
from .bridge_frames import HeadState, Pose2D
from .node import Ros2Context

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
BRIDGE_NODE_NAME = "formation_bridge"
QUATERNION_NORM_TOLERANCE = 1e-3


class Ros2RobotLink:
    """The ROS 2 side of one bridged robot.

    ``origin``: the robot's odom frame in the world (its axle centre at power-on), used with
    ``pose_source="odom"``; ``head_offset_m``: the head point's distance ahead of the axle centre."""

    def __init__(
        self,
        context: Ros2Context,
        robot: int,
        namespace: str,
        *,
        origin: Pose2D,
        head_offset_m: float,
        twist: str = "plain",
        pose_source: str = "odom",
        mocap_topic: str = "mocap_pose",
        node_name: str = BRIDGE_NODE_NAME,
        on_state: Callable[[HeadState], None] | None = None,
    ):
        if twist not in ("plain", "stamped"):
            raise ValueError(f"robot {robot}: twist {twist!r}: expected plain or stamped")
        if pose_source not in ("odom", "mocap"):
            raise ValueError(f"robot {robot}: pose source {pose_source!r}: expected odom or mocap")
        if not math.isfinite(head_offset_m) or head_offset_m < 0:
            raise ValueError(f"robot {robot}: head offset {head_offset_m!r} m: expected a finite d >= 0")
        self.robot = robot
        self.origin = Pose2D(*origin)
        self.head_offset_m = float(head_offset_m)
        self.stamped = twist == "stamped"
        self.pose_source = pose_source
        self.on_state = on_state
        self.counters: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._state: HeadState | None = None
        self._last_twist: tuple[float, float] | None = None
        self.node = context.create_node(node_name, namespace)
        self.cmd_pub = self.node.create_publisher("cmd_vel", TWIST_STAMPED if self.stamped else TWIST)
        self.odom_sub = self.node.create_subscription("odom", ODOMETRY, self._on_odom)
        self.mocap_sub = (
            self.node.create_subscription(mocap_topic, POSE_STAMPED, self._on_mocap) if pose_source == "mocap" else None
        )

    # -- inputs (Zenoh threads) --------------------------------------------------------------

    def _decoded(self, payload: bytes, decode: Callable[[bytes], Any], topic: str) -> Any:
        """``decode(payload)`` with a valid orientation, counted as ``<topic>_received``; a malformed
        payload is counted as ``<topic>_malformed`` and gives None."""
        try:
            msg = decode(payload)
            q = msg.pose
            _check_quaternion(q.qx, q.qy, q.qz, q.qw)
        except bridge_cdr.CdrError:
            self.counters[f"{topic}_malformed"] += 1
            return None
        self.counters[f"{topic}_received"] += 1
        return msg

    def _on_odom(self, payload: bytes, attachment: rmw.Attachment) -> None:
        sample = self._decoded(payload, bridge_cdr.decode_odometry, "odom")
        if sample is None:
            return
        if self.pose_source == "odom":
            state = bridge_frames.head_state_from_odom(sample, self.origin, self.head_offset_m)
            self._set_state(state)
        else:
            with self._lock:
                self._last_twist = (sample.vx, sample.wz)

    def _on_mocap(self, payload: bytes, attachment: rmw.Attachment) -> None:
        pose = self._decoded(payload, bridge_cdr.decode_pose_stamped, "mocap")
        if pose is None:
            return
        with self._lock:
            twist = self._last_twist
        if twist is None:  # no velocity yet: wait for the first odometry
            self.counters["mocap_without_odom"] += 1
            return
        self._set_state(bridge_frames.head_state_from_mocap(pose, twist[0], twist[1], self.head_offset_m))

    def _set_state(self, state: HeadState) -> None:
        with self._lock:
            self._state = state
        if self.on_state is not None:
            self.on_state(state)

    # -- the interface the team side uses ----------------------------------------------------

    def latest_state(self) -> HeadState | None:
        with self._lock:
            return self._state

    def age_s(self, now_s: float | None = None) -> float | None:
        state = self.latest_state()
        if state is None:
            return None
        return (time.time() if now_s is None else now_s) - state.t_s

    def send_velocity(self, v: float, omega: float) -> None:
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"robot {self.robot}: non-finite velocity command ({v}, {omega})")
        now_ns = time.time_ns()
        if self.stamped:
            payload = bridge_cdr.encode_twist_stamped(v, omega, now_ns)
        else:
            payload = bridge_cdr.encode_twist(v, omega)
        self.cmd_pub.publish(payload, now_ns)
        self.counters["cmd_sent"] += 1

    def brake(self) -> None:
        self.send_velocity(0.0, 0.0)
        self.counters["brakes"] += 1

    def diag(self) -> dict:
        keys = ("odom_received", "odom_malformed", "mocap_received", "mocap_malformed", "mocap_without_odom",
                "cmd_sent", "brakes")  # fmt: skip
        d = {k: self.counters[k] for k in keys}
        d["odom_no_attachment"] = self.odom_sub.counters["no_attachment"]
        d["odom_bad_attachment"] = self.odom_sub.counters["bad_attachment"]
        return d

    def close(self) -> None:
        self.node.close()


def _check_quaternion(qx: float, qy: float, qz: float, qw: float) -> None:
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise bridge_cdr.CdrError(f"orientation quaternion of norm {norm:.6f}, expected 1")
