"""``formation ros2-fake-robot``: ROS-free TurtleBot3 Burgers that speak the ROS 2 side over rmw_zenoh.

One process, any number of robots. Per robot, a node ``turtlebot3_node`` in the robot's namespace
(``--ros-namespace-pattern``, default ``robot{id}``) that

- subscribes ``cmd_vel`` (geometry_msgs/msg/Twist, or TwistStamped with ``--twist stamped``);
- runs the Burger's own speed loop and limits (:mod:`.burger`) and integrates its unicycle at
  ``--physics-hz`` (200 Hz);
- publishes ``odom`` (nav_msgs/msg/Odometry) at ``--odom-hz`` (30 Hz): the axle centre in the robot's
  own ``odom`` frame, which starts at (0, 0, 0) at power-on, child frame ``base_footprint``, twist in
  the body frame, stamped with the wall clock;
- brakes to zero (within its deceleration limits) when ``cmd_vel`` is silent for ``--cmd-timeout``
  (0.5 s), as the TurtleBot3 driver does;
- with ``--initial-poses``, also publishes its true pose in the world frame as a motion-capture
  system would (geometry_msgs/msg/PoseStamped on ``mocap_pose``, frame ``world``).

The layout (keys, attachments, liveliness tokens) is rmw_zenoh's (:mod:`.rmw`, :mod:`.node`); the CDR
of the messages is encoded and decoded here with ``rosbags`` (not with the bridge's codec, so the two
check each other). Untrusted input (bad CDR, non-finite numbers, bad attachments) is counted and
dropped; the counters are in the ``--diag`` JSON file (rewritten every second and at exit) and printed
at exit.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import burger, rmw
from .node import Ros2Context, Ros2Node
from .session import open_session

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
NODE_NAME = "turtlebot3_node"
ODOM_FRAME = "odom"
BASE_FRAME = "base_footprint"
WORLD_FRAME = "world"
DIAG_PERIOD_S = 1.0


class CdrError(ValueError):
    """A payload that is not the CDR of the expected message."""


class MessageCodec:
    """CDR of the fake robot's messages, through rosbags' serde and its ROS 2 Jazzy definitions."""

    def __init__(self):
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_JAZZY)
        t = self.store.types
        self._time, self._header = t["builtin_interfaces/msg/Time"], t["std_msgs/msg/Header"]
        self._point, self._quat = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/Quaternion"]
        self._pose, self._vec = t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/Vector3"]
        self._twist = t[TWIST]
        self._pose_cov = t["geometry_msgs/msg/PoseWithCovariance"]
        self._twist_cov = t["geometry_msgs/msg/TwistWithCovariance"]
        self._odom, self._pose_stamped = t[ODOMETRY], t[POSE_STAMPED]

    def decode_twist(self, payload: bytes, stamped: bool) -> tuple[float, float]:
        """(v, omega) of a Twist / TwistStamped: linear.x and angular.z; raises CdrError."""
        from rosbags.serde import SerdeError

        try:
            msg = self.store.deserialize_cdr(payload, TWIST_STAMPED if stamped else TWIST)
        except (SerdeError, ValueError, IndexError) as exc:
            raise CdrError(str(exc)) from None
        twist = msg.twist if stamped else msg
        v, omega = float(twist.linear.x), float(twist.angular.z)
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise CdrError(f"non-finite twist ({v}, {omega})")
        return v, omega

    def _header_of(self, stamp_ns: int, frame_id: str):
        return self._header(stamp=self._time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                            frame_id=frame_id)  # fmt: skip

    def _pose_of(self, x: float, y: float, yaw: float):
        return self._pose(
            position=self._point(x=x, y=y, z=0.0),
            orientation=self._quat(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)),
        )

    def encode_odometry(self, stamp_ns: int, s: burger.BaseState) -> bytes:
        zero = np.zeros(36, dtype=np.float64)
        msg = self._odom(
            header=self._header_of(stamp_ns, ODOM_FRAME),
            child_frame_id=BASE_FRAME,
            pose=self._pose_cov(pose=self._pose_of(s.x, s.y, s.yaw), covariance=zero),
            twist=self._twist_cov(
                twist=self._twist(linear=self._vec(x=s.v, y=0.0, z=0.0), angular=self._vec(x=0.0, y=0.0, z=s.omega)),
                covariance=zero,
            ),
        )
        return bytes(self.store.serialize_cdr(msg, ODOMETRY))

    def encode_pose_stamped(self, stamp_ns: int, x: float, y: float, yaw: float) -> bytes:
        msg = self._pose_stamped(header=self._header_of(stamp_ns, WORLD_FRAME), pose=self._pose_of(x, y, yaw))
        return bytes(self.store.serialize_cdr(msg, POSE_STAMPED))


@dataclass
class FakeRobotOptions:
    robots: tuple[int, ...]
    domain_id: int = 0
    namespace_pattern: str = "robot{id}"
    twist: str = "plain"  # or "stamped"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] | None = None
    zenoh_config: Path | None = None
    initial_poses: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    cmd_timeout_s: float = 0.5
    physics_hz: float = 200.0
    odom_hz: float = 30.0
    mocap_topic: str = "mocap_pose"
    diag: Path | None = None
    limits: burger.BaseLimits = burger.BURGER

    def namespace(self, robot: int) -> str:
        return rmw.normalize_namespace(self.namespace_pattern.format(id=robot))


class FakeRobot:
    """One Burger: its node, its command handling and its physics (the caller runs ``advance``)."""

    def __init__(self, robot: int, node: Ros2Node, codec: MessageCodec, opts: FakeRobotOptions):
        self.robot = robot
        self.node = node
        self.codec = codec
        self.opts = opts
        self.stamped = opts.twist == "stamped"
        self.state = burger.BaseState()  # own odom frame: (0, 0, 0) at power-on
        self.counters: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._setpoint = (0.0, 0.0)
        self._last_cmd_mono: float | None = None
        self._stopped_by_timeout = True
        self.world_origin = opts.initial_poses.get(robot)
        self.odom_pub = node.create_publisher("odom", ODOMETRY)
        self.mocap_pub = node.create_publisher(opts.mocap_topic, POSE_STAMPED) if self.world_origin else None
        self.cmd_sub = node.create_subscription("cmd_vel", TWIST_STAMPED if self.stamped else TWIST, self._on_cmd)

    def _on_cmd(self, payload: bytes, attachment: rmw.Attachment) -> None:
        try:
            v, omega = self.codec.decode_twist(payload, self.stamped)
        except CdrError:
            self.counters["cmd_malformed"] += 1
            return
        with self._lock:
            self._setpoint = (v, omega)
            self._last_cmd_mono = time.monotonic()
        self.counters["cmd_received"] += 1

    def advance(self, dt: float, now_mono: float) -> None:
        """One physics step; a silent cmd_vel (older than the timeout) means a zero set-point."""
        with self._lock:
            fresh = self._last_cmd_mono is not None and now_mono - self._last_cmd_mono <= self.opts.cmd_timeout_s
            v_sp, omega_sp = self._setpoint if fresh else (0.0, 0.0)
        if not fresh and not self._stopped_by_timeout:
            self.counters["cmd_timeouts"] += 1
        self._stopped_by_timeout = not fresh
        burger.step(self.state, v_sp, omega_sp, dt, self.opts.limits)

    def world_pose(self) -> tuple[float, float, float] | None:
        if self.world_origin is None:
            return None
        x0, y0, th0 = self.world_origin
        s = self.state
        c, sn = math.cos(th0), math.sin(th0)
        yaw = math.atan2(math.sin(th0 + s.yaw), math.cos(th0 + s.yaw))
        return x0 + c * s.x - sn * s.y, y0 + sn * s.x + c * s.y, yaw

    def publish(self) -> None:
        now_ns = time.time_ns()
        self.odom_pub.publish(self.codec.encode_odometry(now_ns, self.state), now_ns)
        self.counters["odom_published"] += 1
        pose = self.world_pose()
        if self.mocap_pub is not None and pose is not None:
            self.mocap_pub.publish(self.codec.encode_pose_stamped(now_ns, *pose), now_ns)

    def diag(self) -> dict:
        s = self.state
        sub = self.cmd_sub.counters
        return {
            "namespace": self.node.namespace,
            "cmd_type": self.cmd_sub.ros_type,
            "cmd_key": self.cmd_sub.key,
            "odom_key": self.odom_pub.key,
            "cmd_received": self.counters["cmd_received"],
            "cmd_malformed": self.counters["cmd_malformed"],
            "cmd_no_attachment": sub["no_attachment"],
            "cmd_bad_attachment": sub["bad_attachment"],
            "cmd_timeouts": self.counters["cmd_timeouts"],
            "odom_published": self.counters["odom_published"],
            "odom_pose": [s.x, s.y, s.yaw],
            "velocity": [s.v, s.omega],
            "stopped_by_timeout": self._stopped_by_timeout,
        }


class FakeRobotProcess:
    def __init__(self, opts: FakeRobotOptions):
        self.opts = opts
        self.stop = threading.Event()
        self.robots: list[FakeRobot] = []
        self.overruns = 0
        self.started_wall = time.time()

    def run(self, session) -> None:
        ctx = Ros2Context(session, self.opts.domain_id)
        codec = MessageCodec()
        for rid in self.opts.robots:
            node = ctx.create_node(NODE_NAME, self.opts.namespace(rid))
            self.robots.append(FakeRobot(rid, node, codec, self.opts))
        for r in self.robots:
            print(
                f"ros2-fake-robot: robot {r.robot} ready: node {r.node.namespace.rstrip('/')}/{NODE_NAME}, "
                f"cmd_vel {r.cmd_sub.ros_type}, odom at {self.opts.odom_hz:g} Hz, domain {ctx.domain_id}",
                flush=True,
            )
        try:
            self._loop()
        finally:
            self.write_diag()
            for r in self.robots:
                r.node.close()

    def _loop(self) -> None:
        dt = 1.0 / self.opts.physics_hz
        odom_period = 1.0 / self.opts.odom_hz
        t_phys = time.monotonic()
        next_odom = t_phys
        next_diag = t_phys + DIAG_PERIOD_S
        while not self.stop.is_set():
            now = time.monotonic()
            if now - t_phys > 0.5:  # the machine stalled: do not replay half a second of physics
                self.overruns += 1
                t_phys = now - dt
            while t_phys + dt <= now:
                t_phys += dt
                for r in self.robots:
                    r.advance(dt, t_phys)
            if now >= next_odom:
                for r in self.robots:
                    r.publish()
                next_odom += odom_period
                if next_odom < now:
                    next_odom = now + odom_period
            if now >= next_diag and self.opts.diag is not None:
                self.write_diag()
                next_diag = now + DIAG_PERIOD_S
            self.stop.wait(max(0.0, min(t_phys + dt, next_odom) - time.monotonic()))

    def diag(self) -> dict:
        return {
            "role": "ros2-fake-robot",
            "rmw_zenoh": rmw.RMW_ZENOH_RELEASE,
            "pid": os.getpid(),
            "uptime_s": time.time() - self.started_wall,
            "overruns": self.overruns,
            "robots": {str(r.robot): r.diag() for r in self.robots},
        }

    def write_diag(self) -> None:
        if self.opts.diag is None:
            return
        tmp = self.opts.diag.with_name(self.opts.diag.name + ".tmp")
        tmp.write_text(json.dumps(self.diag(), indent=1))
        os.replace(tmp, self.opts.diag)


def run(opts: FakeRobotOptions) -> int:
    """Run until SIGINT/SIGTERM; close the session in every case (an unclosed session hangs the exit)."""
    proc = FakeRobotProcess(opts)

    def on_signal(signum, frame):
        proc.stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = open_session(opts.connect, opts.listen, opts.zenoh_config)
    try:
        proc.run(session)
    finally:
        session.close()
        for s, h in old.items():
            signal.signal(s, h)
    for r in proc.robots:
        d = r.diag()
        print(
            f"ros2-fake-robot: robot {r.robot}: {d['cmd_received']} cmd_vel, {d['cmd_malformed']} malformed, "
            f"{d['cmd_no_attachment'] + d['cmd_bad_attachment']} without a valid attachment, "
            f"{d['cmd_timeouts']} timeouts, {d['odom_published']} odom",
            file=sys.stderr,
        )
    return 0
