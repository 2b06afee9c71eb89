"""The fake TurtleBot3: its dynamics and limits, its CDR, its options, and the process live on 127.0.0.1.

The live test talks to the process as a ROS 2 node would, with keys written out literally, a hand-built
attachment and rosbags decoding the odometry, so nothing here reuses the code under test for the wire."""

from __future__ import annotations

import math
import struct
import threading
import time

import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

from formation.plant.ros2 import burger
from formation.plant.ros2.fake_robot import CdrError, MessageCodec
from formation.tools.cli.commands import ros2 as ros2_cli
from tests.plant.ros2.fake_robot_proc import FakeRobotProc

B = burger.BURGER
TWIST_KEY_3 = (
    "0/robot3/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
    "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
)
ODOM_KEY_3 = (
    "0/robot3/odom/nav_msgs::msg::dds_::Odometry_/"
    "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
)
ODOM_KEY_4 = ODOM_KEY_3.replace("robot3", "robot4")
STORE = get_typestore(Stores.ROS2_JAZZY)


def run_for(s: burger.BaseState, v_sp: float, w_sp: float, seconds: float, dt: float = 0.005) -> list[tuple]:
    out = []
    for _ in range(round(seconds / dt)):
        burger.step(s, v_sp, w_sp, dt)
        out.append((s.v, s.omega))
    return out


def test_speed_loop_respects_speed_and_acceleration_limits():
    s = burger.BaseState()
    trace = run_for(s, 1.0, 0.0, 1.0)  # asks 1 m/s: clipped to 0.22
    vs = [v for v, _ in trace]
    assert max(vs) <= B.max_speed_mps + 1e-12 and vs[-1] == pytest.approx(B.max_speed_mps, rel=1e-3)
    accel = [(b - a) / 0.005 for a, b in zip([0.0] + vs, vs)]
    assert max(accel) <= B.max_accel_mps2 + 1e-9
    assert max(accel) == pytest.approx(B.max_accel_mps2)  # the limit binds at the start of the step
    assert s.x == pytest.approx(sum(vs) * 0.005, abs=2e-3) and abs(s.y) < 1e-12

    s = burger.BaseState()
    trace = run_for(s, 0.0, 10.0, 2.0)
    ws = [w for _, w in trace]
    assert max(ws) <= B.max_yaw_rate_radps + 1e-12 and ws[-1] == pytest.approx(B.max_yaw_rate_radps, rel=1e-3)
    assert max((b - a) / 0.005 for a, b in zip([0.0] + ws, ws)) <= B.max_yaw_accel_radps2 + 1e-9


def test_yaw_tracks_as_well_as_linear():
    """The issue's complaint about the emulator: a 0.5 rad/s set-point must give 0.5 rad/s, steadily."""
    s = burger.BaseState()
    trace = run_for(s, 0.1, 0.5, 3.0)
    tail = [w for _, w in trace[-200:]]
    assert max(abs(w - 0.5) for w in tail) < 1e-6


def test_wheel_rim_limit_keeps_curvature():
    v, w = burger.clip_setpoint(0.22, 2.84, B)
    assert w / v == pytest.approx(2.84 / 0.22)
    left, right = burger.wheel_speeds_radps(v, w, B)
    assert max(abs(left), abs(right)) * B.wheel_radius_m == pytest.approx(B.max_rim_speed_mps)


def test_integration_follows_a_circle():
    s = burger.BaseState(v=0.1, omega=0.5)
    n = len(run_for(s, 0.1, 0.5, 2 * math.pi / 0.5))  # about one full turn at radius 0.2 m
    assert s.v == 0.1 and s.omega == 0.5
    yaw = 0.5 * n * 0.005  # the exact arc at that time
    assert (s.x, s.y) == pytest.approx((0.2 * math.sin(yaw), 0.2 * (1 - math.cos(yaw))), abs=1e-9)


def test_codec_decodes_twist_and_refuses_garbage():
    codec = MessageCodec()
    t = STORE.types
    vec = t["geometry_msgs/msg/Vector3"]
    msg = t["geometry_msgs/msg/Twist"](linear=vec(x=0.1, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=-0.4))
    assert codec.decode_twist(bytes(STORE.serialize_cdr(msg, "geometry_msgs/msg/Twist")), stamped=False) == (0.1, -0.4)
    raw_be = bytes(STORE.serialize_cdr(msg, "geometry_msgs/msg/Twist", little_endian=False))
    assert codec.decode_twist(raw_be, stamped=False) == (0.1, -0.4)
    for bad in (b"", b"\x00\x01\x00\x00junk", b"\x07\x07\x00\x00" + bytes(48), b"\x00\x01\x00\x00" + bytes(56)):
        with pytest.raises(CdrError):
            codec.decode_twist(bad, stamped=False)
    nan = b"\x00\x01\x00\x00" + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0)
    with pytest.raises(CdrError, match="non-finite"):
        codec.decode_twist(nan, stamped=False)


def test_odometry_is_axle_centre_in_odom_frame_with_body_twist():
    codec = MessageCodec()
    raw = codec.encode_odometry(
        1_700_000_000_250_000_000, burger.BaseState(x=1.0, y=-2.0, yaw=math.pi / 2, v=0.2, omega=0.3)
    )
    m = STORE.deserialize_cdr(raw, "nav_msgs/msg/Odometry")
    assert (m.header.frame_id, m.child_frame_id) == ("odom", "base_footprint")
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1_700_000_000, 250_000_000)
    assert (m.pose.pose.position.x, m.pose.pose.position.y) == (1.0, -2.0)
    assert m.pose.pose.orientation.z == pytest.approx(math.sin(math.pi / 4))
    assert (m.twist.twist.linear.x, m.twist.twist.angular.z) == (0.2, 0.3)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--robots", "3,x"], "--robots '3,x': expected comma-separated robot ids"),
        (["--robots", "3,3"], "expected distinct"),
        (["--robots", "3,4", "--ros-namespace-pattern", "robot"], "robots would share a namespace"),
        (["--robots", "3", "--ros-namespace-pattern", "robot {id}"], "not a valid ROS 2 name token"),
        (["--robots", "3", "--ros-namespace-pattern", "r{idx}"], "--ros-namespace-pattern 'r{idx}'"),
        (["--robots", "3", "--ros-domain", "300"], "--ros-domain 300: expected 0..232"),
        (["--robots", "3", "--initial-poses", "4:0,0,0"], "robot 4 is not in --robots 3"),
        (["--robots", "3", "--initial-poses", "3:0,0"], "expected ID:X,Y,THETA"),
        (["--robots", "3", "--connect", "tcp/nonsense"], "--connect 'tcp/nonsense': expected a Zenoh endpoint"),
        (["--robots", "3", "--cmd-timeout", "0"], "--cmd-timeout 0: expected a positive number"),
        (["--robots", "3", "--zenoh-config", "/nonexistent.json5"], "--zenoh-config /nonexistent.json5: no such file"),
    ],
)
def test_bad_options_give_one_line_errors(argv, message, capsys):
    assert ros2_cli.main(["ros2-fake-robot", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("formation ros2-fake-robot: ") and message in err and "\n" not in err


# ------------------------------------------------------------------------------------------------
# Live: the process on 127.0.0.1
# ------------------------------------------------------------------------------------------------


def hand_attachment(seq: int, gid: bytes = b"T" * 16) -> bytes:
    """rmw_zenoh's attachment written out: int64 seq, int64 ns, LEB128 16, the GID."""
    return struct.pack("<qq", seq, time.time_ns()) + bytes([16]) + gid


def twist_cdr(v: float, w: float) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<6d", v, 0.0, 0.0, 0.0, 0.0, w)


class OdomLog:
    def __init__(self):
        self.samples: list[tuple[float, float, float, float, float]] = []  # stamp, x, y, v, omega
        self.attachments: list[bytes | None] = []
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        m = STORE.deserialize_cdr(sample.payload.to_bytes(), "nav_msgs/msg/Odometry")
        stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        with self.lock:
            self.samples.append((stamp, m.pose.pose.position.x, m.pose.pose.position.y, m.twist.twist.linear.x,
                                 m.twist.twist.angular.z))  # fmt: skip
            self.attachments.append(sample.attachment.to_bytes() if sample.attachment is not None else None)

    def last(self):
        with self.lock:
            return self.samples[-1] if self.samples else None


@pytest.mark.network
def test_fake_robot_live_moves_limits_times_out_and_drops_malformed(tmp_path):
    robot = FakeRobotProc(tmp_path, "--robots", "3,4")
    try:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", f'["{robot.endpoint}"]')
        conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(conf) as s:
            # The graph a ROS 2 tool would build: node, its subscription and its publisher, per robot.
            tokens = []
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and len(tokens) < 6:
                tokens = [str(r.ok.key_expr) for r in s.liveliness().get("@ros2_lv/0/**", timeout=2) if r.ok]
            for ns in ("robot3", "robot4"):
                assert any(t.endswith(f"/NN/%/%{ns}/turtlebot3_node") for t in tokens), tokens
                assert any(f"/MS/%/%{ns}/turtlebot3_node/%{ns}%cmd_vel/geometry_msgs::msg::dds_::Twist_/" in t
                           for t in tokens), tokens  # fmt: skip
                assert any(f"/MP/%/%{ns}/turtlebot3_node/%{ns}%odom/nav_msgs::msg::dds_::Odometry_/" in t
                           for t in tokens), tokens  # fmt: skip

            log3, log4 = OdomLog(), OdomLog()
            sub3 = s.declare_subscriber(ODOM_KEY_3, log3)
            sub4 = s.declare_subscriber(ODOM_KEY_4, log4)
            pub = s.declare_publisher(TWIST_KEY_3)
            seq = 0
            time.sleep(0.5)
            assert log3.last() is not None and log3.last()[1:] == (0.0, 0.0, 0.0, 0.0), "odom starts at the origin"

            # Ask 0.3 m/s (above the Burger's 0.22) for 1.5 s at 20 Hz.
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                seq += 1
                pub.put(twist_cdr(0.3, 0.0), attachment=hand_attachment(seq))
                time.sleep(0.05)
            last_cmd_wall = time.time()
            moving = log3.last()
            assert moving[3] == pytest.approx(0.22, abs=1e-6), "linear speed saturates at 0.22 m/s"
            assert 0.15 < moving[1] < 0.36 and abs(moving[2]) < 1e-9, f"drove forward along odom x: {moving}"

            # Malformed payloads and samples without a valid attachment: counted, dropped, process alive.
            for _ in range(5):
                seq += 1
                pub.put(b"\x00\x01\x00\x00not a twist", attachment=hand_attachment(seq))
            pub.put(twist_cdr(0.1, 0.0))  # no attachment: rmw_zenoh drops such samples
            pub.put(twist_cdr(0.1, 0.0), attachment=b"short")

            # Silence: the robot brakes after its 0.5 s timeout (and not much before).
            time.sleep(1.5)
            with log3.lock:
                after = [x for x in log3.samples if x[0] > last_cmd_wall]
            still_fast = [x for x in after if x[3] > 0.2]
            assert still_fast and still_fast[-1][0] - last_cmd_wall >= 0.3, "kept going until near the timeout"
            stopped = [x for x in after if x[3] == 0.0]
            assert stopped and stopped[0][0] - last_cmd_wall < 1.2, "stopped within timeout + braking"
            assert log3.last()[3] == 0.0 and log3.last()[4] == 0.0
            assert log4.last()[1:] == (0.0, 0.0, 0.0, 0.0), "robot 4 never got a command"

            # Odometry carries rmw_zenoh attachments with consecutive sequence numbers.
            with log3.lock:
                seqs = [struct.unpack_from("<q", a)[0] for a in log3.attachments[-10:]]
                assert all(len(a) == 33 and a[16] == 16 for a in log3.attachments[-10:])
            assert seqs == list(range(seqs[0], seqs[0] + 10))

            time.sleep(1.2)  # one diag period
            d = robot.diag()["robots"]["3"]
            assert d["cmd_malformed"] == 5 and d["cmd_no_attachment"] == 1 and d["cmd_bad_attachment"] == 1
            assert d["cmd_received"] == seq - 5 and d["cmd_timeouts"] == 1
            sub3.undeclare()
            sub4.undeclare()
        assert robot.proc.poll() is None, "the process survived the malformed input"
        t0 = time.monotonic()
        rc, err = robot.end()
        assert rc == 0 and time.monotonic() - t0 < 5, err
        assert "robot 3:" in err and "5 malformed" in err
    finally:
        robot.end()


def test_formation_cli_has_the_command(capsys):
    from formation.tools.cli.main import main

    assert main(["ros2-fake-robot", "--robots", "3", "--ros-domain", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "formation ros2-fake-robot: --ros-domain -1: expected 0..232"
