"""The bridge's ROS side: its hand-written CDR against rosbags, the frame conversion, and a live link to
the fake robot (the two CDR implementations checking each other)."""

from __future__ import annotations

import math
import signal
import struct
import time

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from formation.plant.ros2 import bridge_cdr, bridge_frames
from formation.plant.ros2.bridge_frames import Pose2D
from formation.plant.ros2.bridge_ros_side import Ros2RobotLink
from formation.plant.ros2.node import Ros2Context
from formation.plant.ros2.session import open_session
from tests.plant.ros2.fake_robot_proc import FakeRobotProc

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def _header(sec: int, nanosec: int, frame: str):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame)


def _pose(x, y, z, qx, qy, qz, qw):
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
        orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )


def _twist(vx, vy, vz, wx, wy, wz):
    vec = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/Twist"](linear=vec(x=vx, y=vy, z=vz), angular=vec(x=wx, y=wy, z=wz))


def rosbags_odometry(frame: str = "odom", child: str = "base_footprint", little_endian: bool = True) -> bytes:
    q = (0.0, 0.0, math.sin(0.35), math.cos(0.35))
    msg = T["nav_msgs/msg/Odometry"](
        header=_header(1_700_000_123, 456_000_000, frame),
        child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(1.5, -0.25, 0.01, *q), covariance=np.arange(36.0)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=_twist(0.2, 0.01, 0.0, 0.0, 0.0, -0.7), covariance=np.arange(36.0) * 2
        ),
    )
    return bytes(STORE.serialize_cdr(msg, "nav_msgs/msg/Odometry", little_endian=little_endian))


def test_twist_encoders_equal_rosbags_bytes():
    assert bridge_cdr.encode_twist(0.15, -1.2) == bytes(
        STORE.serialize_cdr(_twist(0.15, 0, 0, 0, 0, -1.2), "geometry_msgs/msg/Twist")
    )
    for frame in ("", "base_link", "abc", "abcd", "a frame with an odd length"):  # every string padding case
        stamp_ns = 1_700_000_000_987_654_321
        ours = bridge_cdr.encode_twist_stamped(0.1, 0.3, stamp_ns, frame)
        ref = T["geometry_msgs/msg/TwistStamped"](
            header=_header(1_700_000_000, 987_654_321, frame), twist=_twist(0.1, 0, 0, 0, 0, 0.3)
        )
        assert ours == bytes(STORE.serialize_cdr(ref, "geometry_msgs/msg/TwistStamped")), frame


@pytest.mark.parametrize("frame, child", [("odom", "base_footprint"), ("o", ""), ("robot3/odom", "robot3/base")])
@pytest.mark.parametrize("little_endian", [True, False])
def test_odometry_decoder_reads_rosbags_bytes(frame, child, little_endian):
    s = bridge_cdr.decode_odometry(rosbags_odometry(frame, child, little_endian))
    assert s.stamp_s == pytest.approx(1_700_000_123.456, abs=1e-6)
    assert (s.frame_id, s.child_frame_id) == (frame, child)
    assert (s.pose.x, s.pose.y, s.pose.z, s.pose.qz, s.pose.qw) == (1.5, -0.25, 0.01, math.sin(0.35), math.cos(0.35))
    assert (s.vx, s.vy, s.wz) == (0.2, 0.01, -0.7)


def test_pose_stamped_decoder_reads_rosbags_bytes():
    msg = T["geometry_msgs/msg/PoseStamped"](header=_header(5, 6, "world"), pose=_pose(1, 2, 3, 0, 0, 0, 1))
    p = bridge_cdr.decode_pose_stamped(bytes(STORE.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")))
    assert (p.frame_id, p.pose) == ("world", bridge_cdr.Pose3D(1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0))
    assert p.stamp_s == pytest.approx(5.000000006)


def test_malformed_odometry_is_refused_with_a_reason():
    good = rosbags_odometry()
    cases = {
        b"": "shorter than the CDR header",
        b"\x00\x03\x00\x00" + good[4:]: "not plain CDR",
        good[:-1]: "679 bytes after the frame ids, expected 680",
        good + bytes(8): "688 bytes after the frame ids",
        good[:10]: "truncated",
        good[:12] + struct.pack("<I", 10_000) + good[16:]: "out of bounds",
        good[:4] + good[4:8] + struct.pack("<I", 2_000_000_000) + good[12:]: "nanosec",
    }
    for raw, reason in cases.items():
        with pytest.raises(bridge_cdr.CdrError, match=reason):
            bridge_cdr.decode_odometry(raw)
    # frame_id "odom" + NUL at bytes 16..20: drop the NUL
    with pytest.raises(bridge_cdr.CdrError, match="NUL"):
        bridge_cdr.decode_odometry(good[:20] + b"x" + good[21:])
    i = good.index(struct.pack("<d", 1.5))
    with pytest.raises(bridge_cdr.CdrError, match="non-finite"):
        bridge_cdr.decode_odometry(good[:i] + struct.pack("<d", math.inf) + good[i + 8 :])


# ------------------------------------------------------------------------------------------------
# Frames
# ------------------------------------------------------------------------------------------------

D = 0.1  # head offset, m
ORIGIN = Pose2D(1.0, 2.0, math.pi / 2)  # the scenario's pose of the axle centre at power-on


def odom_sample(x, y, yaw, v=0.0, w=0.0, stamp=10.0) -> bridge_cdr.OdometrySample:
    pose = bridge_cdr.Pose3D(x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    return bridge_cdr.OdometrySample(stamp, "odom", "base_footprint", pose, v, 0.0, w)


def test_robot_started_at_scenario_pose_reports_world_head_positions():
    at_start = bridge_frames.head_state_from_odom(odom_sample(0, 0, 0), ORIGIN, D)
    assert at_start[1:4] == pytest.approx((1.0, 2.0 + D, math.pi / 2))
    # 0.5 m forward in its own odom frame: +y in the world
    ahead = bridge_frames.head_state_from_odom(odom_sample(0.5, 0, 0, v=0.2), ORIGIN, D)
    assert ahead == pytest.approx((10.0, 1.0, 2.5 + D, math.pi / 2, 0.2, 0.0))
    # then a quarter turn left on the spot: heading pi, head point d behind in world x
    turned = bridge_frames.head_state_from_odom(odom_sample(0.5, 0, math.pi / 2, w=0.4), ORIGIN, D)
    assert turned[1:] == pytest.approx((1.0 - D, 2.5, math.pi, 0.0, 0.4))
    # odom y (left of the start heading) is world -x
    left = bridge_frames.head_state_from_odom(odom_sample(0.0, 0.3, 0), ORIGIN, 0.0)
    assert left[1:3] == pytest.approx((0.7, 2.0))


def test_head_velocity_is_the_derivative_of_the_head_point():
    th, v, w, dt = 0.7, 0.2, 0.5, 1e-6
    p0 = bridge_frames.head_point(Pose2D(0, 0, th), D)
    p1 = bridge_frames.head_point(Pose2D(v * dt * math.cos(th), v * dt * math.sin(th), th + w * dt), D)
    fd = ((p1[0] - p0[0]) / dt, (p1[1] - p0[1]) / dt)
    assert bridge_frames.head_velocity(th, v, w, D) == pytest.approx(fd, rel=1e-5)


def test_axle_from_head_inverts_head_point_and_compose_wraps():
    head = Pose2D(3.0, -1.0, -2.5)
    axle = bridge_frames.axle_from_head(head, D)
    assert bridge_frames.head_point(axle, D) == pytest.approx((3.0, -1.0))
    back = bridge_frames.compose(Pose2D(0, 0, 3.0), Pose2D(0, 0, 1.0))
    assert back.theta == pytest.approx(4.0 - 2 * math.pi)


def test_mocap_pose_gives_the_head_point_with_odometry_velocities():
    pose = bridge_cdr.PoseSample(
        7.0, "world", bridge_cdr.Pose3D(1.0, 2.0, 0.0, 0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    )
    st = bridge_frames.head_state_from_mocap(pose, 0.1, -0.2, D)
    assert st == pytest.approx((7.0, 1.0, 2.0 + D, math.pi / 2, 0.1, -0.2))


# ------------------------------------------------------------------------------------------------
# Live: a link per pose source to the fake robot started at the scenario pose
# ------------------------------------------------------------------------------------------------


def wait_for(pred, timeout_s: float = 10.0, period_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period_s)
    return pred()


@pytest.mark.network
def test_link_drives_the_fake_robot_and_both_pose_sources_agree(tmp_path):
    robot = FakeRobotProc(tmp_path, "--robots", "3", "--initial-poses", f"3:1,2,{math.pi / 2}", "--twist", "stamped")
    session = open_session(connect=[robot.endpoint])
    try:
        ctx = Ros2Context(session)
        by_odom = Ros2RobotLink(ctx, 3, "/robot3", origin=ORIGIN, head_offset_m=D, twist="stamped")
        by_mocap = Ros2RobotLink(ctx, 3, "/robot3", origin=Pose2D(0, 0, 0), head_offset_m=D, twist="stamped",
                                 pose_source="mocap", node_name="formation_bridge_mocap")  # fmt: skip
        assert wait_for(lambda: by_odom.latest_state() is not None and by_mocap.latest_state() is not None)
        assert by_odom.latest_state()[1:4] == pytest.approx((1.0, 2.0 + D, math.pi / 2), abs=1e-9)

        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            by_odom.send_velocity(0.1, 0.0)
            time.sleep(0.05)
        moving = by_odom.latest_state()
        assert moving.v == pytest.approx(0.1, abs=1e-3) and moving.omega == pytest.approx(0.0, abs=1e-9)
        assert moving.x == pytest.approx(1.0, abs=1e-6) and 2.0 + D + 0.05 < moving.y < 2.0 + D + 0.15
        for _ in range(10):
            by_odom.brake()
            time.sleep(0.05)
        assert wait_for(lambda: by_odom.latest_state().v == 0.0, timeout_s=3.0)
        time.sleep(0.2)  # both topics carry the same instants once the robot stands still
        a, b = by_odom.latest_state(), by_mocap.latest_state()
        assert a[1:] == pytest.approx(b[1:], abs=1e-9), (a, b)
        assert by_odom.age_s() < 1.0
        d = by_odom.diag()
        assert d["odom_malformed"] == 0 and d["odom_bad_attachment"] == 0 and d["cmd_sent"] >= 20
        assert robot.diag()["robots"]["3"]["cmd_malformed"] == 0
        with pytest.raises(ValueError, match="non-finite"):
            by_odom.send_velocity(math.nan, 0.0)
        by_odom.close()
        by_mocap.close()
        rc, err = robot.end(signal.SIGINT)
        assert rc == 0 and "robot 3:" in err, err
    finally:
        session.close()
        robot.end()


@pytest.mark.network
def test_link_counts_and_drops_malformed_odometry():
    session = open_session()
    try:
        link = Ros2RobotLink(Ros2Context(session), 4, "/robot4", origin=ORIGIN, head_offset_m=D)
        pub = session.declare_publisher(link.odom_sub.key)
        att = struct.pack("<qq", 1, time.time_ns()) + b"\x10" + b"G" * 16
        pub.put(b"\x00\x01\x00\x00garbage", attachment=att)
        pub.put(rosbags_odometry()[:-8], attachment=att)
        pub.put(rosbags_odometry())  # no attachment: dropped before decoding, as rmw_zenoh does
        assert wait_for(lambda: link.diag()["odom_malformed"] == 2 and link.diag()["odom_no_attachment"] == 1)
        assert link.latest_state() is None
        pub.put(rosbags_odometry(), attachment=att)
        assert wait_for(lambda: link.latest_state() is not None)
        assert link.latest_state().t_s == pytest.approx(1_700_000_123.456) and link.diag()["odom_received"] == 1
        pub.undeclare()
        link.close()
    finally:
        session.close()
