"""The ROS 2 bridge live on 127.0.0.1: a team with robots 3 and 4 behind it and the fake TurtleBot3s
converges; a stop, the launcher's loss or SIGINT to the bridge brakes the robots; malformed odometry
is counted and dropped; a robot whose odometry stops is braked and reported. Every process is ended
by pid."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from formation import scenario as scenario_mod
from formation.net.bus import Bus, make_config
from formation.plant.ros2 import rmw
from formation.plant.ros2.node import Ros2Context
from formation.plant.ros2.session import open_session
from tests.plant.ros2.fake_robot_proc import FakeRobotProc
from tests.procs import REPO, LauncherProcess, Reaper, free_port, fresh_namespace

pytestmark = pytest.mark.network
STORE = get_typestore(Stores.ROS2_JAZZY)
BRIDGED = (3, 4)


class TeamStandIn:
    """The team around a bridge, played from the test: the launcher (token, start, stop) and the
    agents of the bridged robots (velocity commands at the control rate); the other roles' tokens."""

    def __init__(self, scenario, namespace: str):
        self.s = scenario
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.launcher = Bus("launcher", namespace, make_config([self.endpoint], []))
        self.agents = {r: Bus(f"agent/{r}", namespace, make_config([], [self.endpoint])) for r in BRIDGED}
        emulated = [r for r in scenario.robot_ids if r not in BRIDGED]
        self.others = ["leader", "monitor", "plant/" + "-".join(map(str, emulated))]
        self.others += [f"agent/{f.id}" for f in scenario.followers if f.id not in BRIDGED]
        self.alive: set[str] = set()
        self.launcher.watch_alive(lambda role, up: (self.alive.add if up else self.alive.discard)(role))
        self._tokens = [
            self.launcher.session.liveliness().declare_token(self.launcher.keys.alive(r)) for r in self.others
        ]
        for a in self.agents.values():
            a.declare_alive()
        self.launcher.declare_alive()
        self.setpoint = (0.0, 0.0)
        self.t0: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def wait_for(self, role: str, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while role not in self.alive and time.monotonic() < deadline:
            time.sleep(0.05)
        return role in self.alive

    def start(self, duration_s: float = 30.0) -> None:
        r = self.s.rates
        self.t0 = time.time() + 1.0
        roles = ["launcher", "plant/3-4", *[f"agent/{i}" for i in BRIDGED], *self.others]
        self.launcher.publisher(self.launcher.keys.start, realtime=False)(
            "start",
            {"t0_wall_s": self.t0, "clock": "wall", "roles": roles, "duration_s": duration_s,
             "physics_hz": r.physics_hz, "sensor_hz": r.sensor_hz, "control_hz": r.control_hz},
        )  # fmt: skip
        self._thread = threading.Thread(target=self._command, daemon=True)
        self._thread.start()

    def _command(self) -> None:
        r = self.s.rates
        send = {i: a.publisher(a.keys.cmd(i)) for i, a in self.agents.items()}
        steps = r.physics_hz // r.control_hz
        while not self._stop.is_set():
            k = int((time.time() - self.t0) * r.control_hz)
            if k >= 0:
                v, w = self.setpoint
                for i, snd in send.items():
                    f = {"robot": i, "step": k * steps, "t_s": k * steps / r.physics_hz, "mode": "velocity",
                         "v_mps": v, "omega_radps": w}  # fmt: skip
                    snd("cmd", f)
            time.sleep(1.0 / r.control_hz)

    def stop(self) -> None:
        self.launcher.publisher(self.launcher.keys.stop, realtime=False)("stop", {"reason": "test stop"})

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for b in self.agents.values():
            b.close()
        self.launcher.close()


def start_bridge(tmp: Path, scenario_path: Path, namespace: str, team: str, ros: str, *extra: str):
    argv = [sys.executable, "-m", "formation.tools.cli.main", "bridge", "ros2", "--robots", "3,4",
            "--scenario", str(scenario_path), "--namespace", namespace, "--connect", team, "--ros-connect", ros,
            "--out", str(tmp), *extra]  # fmt: skip
    return subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def turtlebot3(tmp: Path):
    s = scenario_mod.load("turtlebot3")
    path = tmp / "scenario.toml"
    path.write_text(s.to_toml())
    return s, path


def test_the_team_converges_with_robots_3_and_4_behind_the_bridge_and_the_fake_turtlebots(tmp_path):
    reaper = Reaper()
    out = tmp_path / "run"
    run = LauncherProcess(
        ["--scenario", "turtlebot3", "--duration", "15", "--bridge", "3,4", "--bridge-cmd", "ros2", "--fake-robots",
         "--no-rerun"], out, fresh_namespace("ros2br"), reaper,
    )  # fmt: skip
    try:
        assert run.wait_spawned(60), run.output
        assert run.wait(150) == 0, run.output
        m = json.loads((out / "metrics.json").read_text())
        ts = np.load(out / "timeseries.npz")
        assert m["run"]["exit"] == "ok"
        assert m["final_E"] < 0.25 * ts["E"][0], (m["final_E"], ts["E"][0])  # generous: 0.03 m of ~1 m here
        bridge = json.loads((out / "diag" / "plant-3-4.json").read_text())
        assert bridge["brake_reason"] == "end of run"
        for r in ("3", "4"):
            assert bridge["robots"][r]["samples_published"] > 200  # ~28 Hz of odometry for 15 s
            assert bridge["robots"][r]["commands_torque_refused"] == 0
        fake = json.loads((out / "diag" / "ros2-fake-robot.json").read_text())
        assert all(fake["robots"][r]["cmd_received"] > 300 for r in ("3", "4"))
        # bridged runs fill metrics.json's realtime from the bridge (and the emulator)
        rt = m["realtime"]
        assert rt["achieved_sensor_hz"] is not None and 20 < rt["achieved_sensor_hz"] <= 51
        assert rt["loop_latency_ms_p50"] is not None and rt["lateness_ms_p50"] is not None
        # the agents of bridged robots ran nearly every tick on off-grid samples (contract v2)
        agent3 = json.loads((out / "diag" / "agent-3.json").read_text())
        assert agent3["ticks_done"] > 0.9 * 15 * 50
    finally:
        reaper.cleanup()
        assert not reaper.survivors()


def test_a_hand_started_bridges_figures_reach_metrics_json_over_zenoh(tmp_path):
    """``formation run --bridge 3,4`` without --bridge-cmd, the bridge started by hand with its own --out
    (as on another host): the launcher collects its diagnostics over Zenoh, so realtime and the
    hardware report's sensor rates are the robot sides' (the fake robots' odometry: 30 Hz)."""
    reaper = Reaper()
    out, bridge_out = tmp_path / "run", tmp_path / "bridge-host"
    port = free_port()
    fake = FakeRobotProc(tmp_path, "--robots", "3,4")
    bridge = None
    run = LauncherProcess(
        ["--scenario", "turtlebot3", "--duration", "8", "--bridge", "3,4", "--port", str(port), "--no-rerun"],
        out, fresh_namespace("ros2hand"), reaper,
    )  # fmt: skip
    try:
        assert run.wait_for("waiting for plant/3-4 (started elsewhere)", 60), run.output
        bridge = start_bridge(bridge_out, out / "scenario.toml", run.namespace, f"tcp/127.0.0.1:{port}", fake.endpoint)
        reaper.track(bridge.pid)
        assert run.wait(150) == 0, run.output
        assert bridge.wait(30) == 0
        m = json.loads((out / "metrics.json").read_text())
        assert m["run"]["exit"] == "ok"
        collected = json.loads((out / "diag" / "plant-3-4.json").read_text())
        assert collected["collected_over"] == "zenoh" and collected["final"], collected.get("stop_reason")
        assert collected["kind"] == "ros2-bridge" and collected["brake_reason"] == "end of run"
        # its own file went to its own --out
        assert json.loads((bridge_out / "diag" / "plant-3-4.json").read_text())["brake_reason"] == "end of run"
        rt = m["realtime"]
        assert rt["achieved_sensor_hz"] is not None and 10 < rt["achieved_sensor_hz"] <= 51
        assert rt["loop_latency_ms_p50"] is not None and rt["lateness_ms_p50"] is not None
        rates = m["hardware"]["rates_achieved_hz"]
        for r in ("3", "4"):  # odometry at 30 Hz, one sample per 50 Hz period at most
            assert 10 < rates["sensor_by_robot"][r] <= 31, rates
            assert rates["sensor_by_robot"][r] == collected["robots"][r]["achieved_sensor_hz"]
        assert rates["sensor"] == min(rates["sensor_by_robot"].values()) < rates["sensor_recorded"]
        assert m["monitor"]["held_samples"] > 0  # the rows' 50 Hz include held periods
    finally:
        if bridge is not None and bridge.poll() is None:
            bridge.kill()
            bridge.wait(5)
        reaper.cleanup()
        fake.end()
        assert not reaper.survivors()


@pytest.mark.parametrize("how", ["ctl/stop", "launcher lost", "SIGINT"])
def test_stopping_the_team_brakes_the_fake_robots_within_their_timeout(tmp_path, how):
    s, path = turtlebot3(tmp_path)
    ns = fresh_namespace("ros2stop")
    fake = FakeRobotProc(tmp_path, "--robots", "3,4")
    team = TeamStandIn(s, ns)
    bridge = start_bridge(tmp_path, path, ns, team.endpoint, fake.endpoint)
    try:
        assert team.wait_for("plant/3-4"), bridge.stdout.read() if bridge.poll() is not None else "no token"
        team.setpoint = (0.15, 0.4)
        team.start()
        time.sleep(3.0)
        moving = fake.diag()["robots"]["3"]["velocity"]
        assert moving[0] == pytest.approx(0.15, abs=0.02), moving
        t_stop = time.monotonic()
        if how == "ctl/stop":
            team.stop()
        elif how == "SIGINT":  # Ctrl-C in the bridge's terminal: the team goes on, the bridge brakes and ends
            bridge.send_signal(signal.SIGINT)
        else:  # the launcher's token vanishes: the team is gone (the agents' commands go on here)
            team.launcher.close()
        assert bridge.wait(10) == 0
        out = bridge.stdout.read()
        assert "Traceback" not in out, out
        # at rest within the fake robot's cmd_vel timeout (0.5 s) plus its braking time; its diag file is
        # rewritten once a second, so poll it for up to that much longer (a loaded machine adds more)
        deadline = t_stop + 0.5 + 0.3 + 3.0
        while True:
            d = fake.diag()["robots"]["3"]
            if d["velocity"] == [0.0, 0.0] or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert d["velocity"] == [0.0, 0.0], (d, out)
        diag = json.loads((tmp_path / "diag" / "plant-3-4.json").read_text())
        want = {"ctl/stop": "stop from launcher: test stop", "SIGINT": "SIGINT"}.get(how, "the launcher")
        assert want in diag["brake_reason"], diag["brake_reason"]
        assert diag["brakes"]["run_over"] > 0
    finally:
        team.close()
        if bridge.poll() is None:
            bridge.kill()
            bridge.wait(5)
        fake.end()


def odometry(stamp_ns: int, x: float) -> bytes:
    t = STORE.types
    vec, zero = t["geometry_msgs/msg/Vector3"], np.zeros(36)
    msg = t["nav_msgs/msg/Odometry"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id="odom"
        ),
        child_frame_id="base_footprint",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=zero,
        ),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=vec(x=0.1, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)),
            covariance=zero,
        ),
    )
    return bytes(STORE.serialize_cdr(msg, "nav_msgs/msg/Odometry"))


def test_malformed_odometry_is_counted_and_a_silent_robot_is_braked_and_reported(tmp_path):
    """The test plays robots 3 and 4 on the ROS side itself: bad CDR, then good odometry, then silence
    for robot 3 while its agent keeps asking it to move."""
    s, path = turtlebot3(tmp_path)
    ns = fresh_namespace("ros2odom")
    ros_port = free_port()
    ros_endpoint = f"tcp/127.0.0.1:{ros_port}"
    session = open_session(listen=[ros_endpoint])
    ctx = Ros2Context(session)
    twists: dict[int, list[tuple[float, float, float]]] = {3: [], 4: []}
    pubs, nodes = {}, []
    for r in BRIDGED:
        node = ctx.create_node("turtlebot3_node", f"robot{r}")
        nodes.append(node)
        pubs[r] = node.create_publisher("odom", "nav_msgs/msg/Odometry")

        def on_twist(payload: bytes, att: rmw.Attachment, r: int = r) -> None:
            m = STORE.deserialize_cdr(payload, "geometry_msgs/msg/Twist")
            twists[r].append((time.monotonic(), m.linear.x, m.angular.z))

        node.create_subscription("cmd_vel", "geometry_msgs/msg/Twist", on_twist)
    team = TeamStandIn(s, ns)
    bridge = start_bridge(tmp_path, path, ns, team.endpoint, ros_endpoint, "--odom-timeout", "0.3")
    try:
        assert team.wait_for("plant/3-4")
        team.setpoint = (0.1, 0.0)
        team.start()
        while time.time() < team.t0 + 0.2:
            time.sleep(0.01)
        for r in BRIDGED:  # malformed: a truncated Odometry, a payload of garbage, both with valid attachments
            pubs[r].publish(odometry(time.time_ns(), 0.0)[:40])
            pubs[r].publish(b"\x00\x01\x00\x00not an odometry at all")
        t_silent = None
        end = time.monotonic() + 4.0
        while time.monotonic() < end:
            now_ns = time.time_ns()
            for r in BRIDGED:
                if r == 3 and time.monotonic() > end - 2.5:  # robot 3's odometry stops 1.5 s in
                    t_silent = t_silent or time.monotonic()
                    continue
                pubs[r].publish(odometry(now_ns, 0.1 * (now_ns / 1e9 - team.t0)))
            time.sleep(1 / 30)
        team.stop()
        assert bridge.wait(10) == 0
        out = bridge.stdout.read()
        diag = json.loads((tmp_path / "diag" / "plant-3-4.json").read_text())
        for r in ("3", "4"):
            assert diag["robots"][r]["odom_malformed"] == 2, (diag["robots"][r], out)
        assert diag["robots"]["3"]["odom_silences"] == 1 and diag["robots"]["4"]["odom_silences"] == 0
        assert any("robot 3: odometry stopped" in e["text"] for e in diag["events"]), diag["events"]
        assert "robot 3: odometry stopped" in out
        assert diag["brakes"]["odom_silent"] > 0
        # robot 3 was told to move while its odometry came, and held at zero once it was silent
        before = [v for t, v, _ in twists[3] if t < t_silent]
        after = [v for t, v, _ in twists[3] if t > t_silent + 0.3 + 0.1]
        assert max(before) == pytest.approx(0.1) and after and all(v == 0.0 for v in after)
        # robot 4 kept moving until the stop
        assert [v for t, v, _ in twists[4] if t_silent + 0.5 < t < t_silent + 2.0].count(0.1) > 10
        assert not any(math.isnan(v) for _, v, _ in twists[4])
    finally:
        team.close()
        if bridge.poll() is None:
            bridge.kill()
            bridge.wait(5)
        for node in nodes:
            node.close()
        session.close()
