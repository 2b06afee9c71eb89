"""A robot bridge written from the wire contract alone (docs/wire-contract.md): a template.

It uses only eclipse-zenoh and msgpack, none of the project's code, to show that the contract is
enough to put a real robot in the team in place of the emulator. The "robot" here is a stand-in:
a unicycle whose motor controller tracks velocity set-points with a first-order lag, which is how
most real differential-drive robots (cmd_vel) behave. Replace `FakeVelocityRobot` with your
robot's driver (read odometry, send velocity set-points) and keep the rest.

The team's agents send wheel torques (the paper's law is torque-level). A velocity-controlled
robot cannot apply torques, so the bridge turns them into the body accelerations they would give
the nominal model (Mbar^-1 Bbar tau, eq. 8) and integrates those into velocity set-points.

Run a team whose robot 6 (the leader) is this bridge:

    formation run --bridge 6 --port 7460 --namespace demo --out runs/bridged &
    python examples/bridge_template.py --robot 6 --namespace demo --connect tcp/127.0.0.1:7460
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time

import msgpack
import zenoh

SCHEMA_VERSION = 1


class FakeVelocityRobot:
    """Stand-in for a real robot: unicycle kinematics, velocity set-points tracked with lag ``tau_s``."""

    def __init__(self, x: float, y: float, theta: float, tau_s: float = 0.05):
        self.x, self.y, self.theta, self.v, self.omega = x, y, theta, 0.0, 0.0
        self.v_sp, self.omega_sp = 0.0, 0.0
        self.tau_s = tau_s

    def set_velocity(self, v: float, omega: float) -> None:
        self.v_sp, self.omega_sp = v, omega

    def step(self, dt: float) -> None:
        k = dt / self.tau_s
        self.v += k * (self.v_sp - self.v)
        self.omega += k * (self.omega_sp - self.omega)
        self.x += dt * self.v * math.cos(self.theta)
        self.y += dt * self.v * math.sin(self.theta)
        self.theta += dt * self.omega


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", type=int, required=True)
    p.add_argument("--namespace", required=True)
    p.add_argument("--connect", action="append", default=[])
    p.add_argument(
        "--pose",
        type=float,
        nargs=3,
        default=[0.25, 0.0, 0.0],
        metavar=("X", "Y", "THETA"),
        help="initial head-point pose (m, m, rad); the paper's leader by default",
    )
    p.add_argument("--physics-hz", type=int, default=1000, help="the scenario's physics_hz (time base of steps)")
    p.add_argument("--sensor-hz", type=int, default=100)
    p.add_argument("--duration", type=float, default=15.0)
    p.add_argument("--command-timeout-ms", type=float, default=100.0)
    # the nominal robot of the scenario: d, R, r, m, I (Section 4 of the paper)
    p.add_argument(
        "--model", type=float, nargs=5, default=[0.04, 0.0265, 0.02, 0.032, 1.7e-4], metavar=("D", "R", "r", "M", "I")
    )
    args = p.parse_args()
    d, big_r, r, m, inertia = args.model
    yaw = inertia - m * d * d

    root = f"formation/{args.namespace}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    conf.insert_json5("scouting/multicast/enabled", "false")

    # the robot's axle centre is d behind the head point
    x, y, th = args.pose
    robot = FakeVelocityRobot(x - d * math.cos(th), y - d * math.sin(th), th)
    lock = threading.Lock()
    state = {"t0": None, "stop": False, "last_cmd": None, "v_sp": 0.0, "w_sp": 0.0, "seq": 0}

    def on_cmd(sample: zenoh.Sample) -> None:
        try:
            msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            if msg.get("v") != SCHEMA_VERSION or msg.get("robot") != args.robot:
                return  # a real bridge counts these
            with lock:
                now = time.time()
                if msg["mode"] == "velocity":
                    state["v_sp"], state["w_sp"] = float(msg["v_mps"]), float(msg["omega_radps"])
                else:
                    # torques -> the body accelerations they give the nominal model -> velocity set-points
                    tl, tr = (float(t) for t in msg["tau"])
                    dt = 0.0 if state["last_cmd"] is None else min(now - state["last_cmd"], 0.1)
                    state["v_sp"] = robot.v + (tl + tr) / (r * m) * dt
                    state["w_sp"] = robot.omega + big_r * (tl - tr) / (r * yaw) * dt
                state["last_cmd"] = now
        except (ValueError, KeyError, TypeError, msgpack.UnpackException):
            return

    def on_ctl(sample: zenoh.Sample) -> None:
        msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        with lock:
            if msg.get("type") == "start":
                state["t0"] = float(msg["t0_wall_s"])
            elif msg.get("type") == "stop":
                state["stop"] = True

    def on_signal(*_: object) -> None:
        state["stop"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    with zenoh.open(conf) as session:
        pub = session.declare_publisher(
            f"{root}/robot/{args.robot}/sensor",
            encoding=zenoh.Encoding("application/msgpack"),
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        subs = [
            session.declare_subscriber(f"{root}/robot/{args.robot}/cmd", on_cmd),
            session.declare_subscriber(f"{root}/ctl/*", on_ctl),
        ]
        token = session.liveliness().declare_token(f"{root}/alive/plant/{args.robot}")
        while state["t0"] is None and not state["stop"]:
            time.sleep(0.01)
        if not state["stop"]:
            t0 = state["t0"]
            sensor_steps = args.physics_hz // args.sensor_hz
            k = 0
            last = t0
            while not state["stop"] and k * sensor_steps < args.duration * args.physics_hz:
                due = t0 + k * sensor_steps / args.physics_hz
                time.sleep(max(0.0, due - time.time()))
                now = time.time()
                with lock:
                    stale = state["last_cmd"] is None or now - state["last_cmd"] > args.command_timeout_ms / 1000
                    robot.set_velocity(0.0, 0.0) if stale else robot.set_velocity(state["v_sp"], state["w_sp"])
                    robot.step(max(0.0, now - last))
                    last = now
                    hx = robot.x + d * math.cos(robot.theta)  # report the head point
                    hy = robot.y + d * math.sin(robot.theta)
                    step = k * sensor_steps
                    state["seq"] += 1
                    msg = {
                        "v": SCHEMA_VERSION,
                        "type": "sensor",
                        "sender": f"plant/{args.robot}",
                        "seq": state["seq"],
                        "sent_s": now,
                        "robot": args.robot,
                        "step": step,
                        "t_s": step / args.physics_hz,
                        "state": [hx, hy, robot.theta, robot.v, robot.omega],
                    }
                pub.put(msgpack.packb(msg, use_bin_type=True))
                k += 1
        token.undeclare()
        for s in subs:
            s.undeclare()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
