"""A robot bridge written from the wire contract alone (docs/wire-contract.md, version 2): a template.

It uses only eclipse-zenoh, msgpack and the standard library (none of the project's code), to show that
the contract is enough to put real robots in the team in place of the emulator. One process serves any
number of robots: it declares the role ``plant/<ids joined by ->`` (``plant/3-4``), the role
``formation run --bridge 3,4`` waits for. The "robots" here are stand-ins: unicycles whose motor
controller tracks velocity set-points with a first-order lag, which is how most real differential-drive
robots (cmd_vel) behave. Replace ``FakeVelocityRobot`` with your robot's driver (read odometry, send
velocity set-points) and keep the rest.

What it does, by the contract's sections:
- start: reads version 1 and 2 ``start`` messages (a version 2 start carries the duration and rates,
  which then replace the scenario's); ``stop`` only from the launcher;
- sensor: the state of each robot's head point in the world frame, stamped with the instant it was
  measured (``t_s``) and ``step = floor(t_s * physics_hz)``;
- cmd: velocity mode as set-points; torque mode (``tau`` index 0 the RIGHT wheel) through the nominal
  torque model into body accelerations, integrated into velocity set-points; the newest command by step
  holds, an older one is ignored; the watchdog brings a robot to rest without fresh commands;
- the end: every robot is braked (zero set-points) on ``stop``, at the end of the duration, when the
  launcher's token ``alive/launcher`` disappears, and on SIGINT/SIGTERM; then the process exits;
- diag: a minimal ``diag/<role>`` once a second and once more at the end (``"final": true``): samples
  published and the sensor rate achieved, per robot and for the process, which ``formation run`` puts
  into metrics.json (``realtime``, and the hardware report's rates).

Run a team whose robots 3 and 4 are this bridge:

    formation run --bridge 3,4 --port 7460 --namespace demo --out runs/bridged &
    python examples/bridge_template.py --robots 3,4 --scenario runs/bridged/scenario.toml \\
        --namespace demo --connect tcp/127.0.0.1:7460
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time
import tomllib

import msgpack
import zenoh

SCHEMA_VERSION = 2
ACCEPTED_VERSIONS = (1, 2)
BRAKE_HOLD_S = 0.5  # after the end, a stop or the team's loss: keep the robots braked this long, then exit


class FakeVelocityRobot:
    """Stand-in for a real robot: unicycle kinematics, velocity set-points tracked with lag ``tau_s``."""

    def __init__(self, x: float, y: float, theta: float, tau_s: float = 0.05):
        self.x, self.y, self.theta, self.v, self.omega = x, y, theta, 0.0, 0.0
        self.v_sp, self.omega_sp = 0.0, 0.0
        self.tau_s = tau_s

    def set_velocity(self, v: float, omega: float) -> None:
        self.v_sp, self.omega_sp = v, omega

    def step(self, dt: float) -> None:
        k = min(1.0, dt / self.tau_s)
        self.v += k * (self.v_sp - self.v)
        self.omega += k * (self.omega_sp - self.omega)
        self.x += dt * self.v * math.cos(self.theta)
        self.y += dt * self.v * math.sin(self.theta)
        self.theta += dt * self.omega


def floor_step(t_s: float, physics_hz: int) -> int:
    """``floor(t_s * physics_hz)``, robust to rounding: the largest step with step / physics_hz <= t_s."""
    k = math.floor(t_s * physics_hz)
    if (k + 1) / physics_hz <= t_s:
        k += 1
    elif k / physics_hz > t_s:
        k -= 1
    return k


def read_scenario(path: str, robots: list[int]) -> dict:
    """What a bridge needs from the scenario file: rates, duration, watchdog, per robot pose and model."""
    with open(path, "rb") as f:
        sc = tomllib.load(f)
    base = sc.get("robot", {})
    tables = {sc["leader"]["id"]: sc["leader"], **{f["id"]: f for f in sc.get("followers", [])}}
    out = {
        "physics_hz": sc["rates"]["physics_hz"],
        "sensor_hz": sc["rates"]["sensor_hz"],
        "duration_s": sc["duration_s"],
        "command_timeout_s": sc.get("plant", {}).get("command_timeout_ms", 100.0) / 1000.0,
        "robots": {},
    }
    for r in robots:
        if r not in tables:
            raise SystemExit(f"bridge_template: robot {r} is not in {path} (robots: {sorted(tables)})")
        t = {**base, **tables[r]}  # per-robot overrides of [robot]
        model = [t.get(k, d) for k, d in (("head_offset_m", 0.04), ("half_width_m", 0.0265),
                 ("wheel_radius_m", 0.02), ("mass_kg", 0.032), ("inertia_kgm2", 1.7e-4))]  # fmt: skip
        out["robots"][r] = {"pose": tuple(t["initial_pose"]), "model": model}
    return out


class BridgedRobot:
    """One robot: its stand-in (or driver), its newest command and its sensor publisher."""

    def __init__(self, rid: int, pose: tuple[float, float, float], model: list[float], pub):
        self.id = rid
        self.d, self.big_r, self.r, self.m, inertia = model
        self.yaw = inertia - self.m * self.d * self.d  # I - m d^2 of the torque model
        x, y, th = pose  # the initial pose is the head point's; the axle centre is d behind it
        self.robot = FakeVelocityRobot(x - self.d * math.cos(th), y - self.d * math.sin(th), th)
        self.pub = pub
        self.seq = 0
        self.newest_step = -1
        self.cmd_t_s: float | None = None  # the newest command's tick (s since t0)
        self.v_sp = self.w_sp = 0.0
        self.last_torque_wall: float | None = None
        self.watchdog_brakes = 0  # times fresh commands stopped coming and the watchdog braked
        self.was_stale = False
        self.samples_published = 0

    def command(self, msg: dict, now: float) -> None:
        if msg["step"] <= self.newest_step:
            return  # older than the newest applied
        self.newest_step, self.cmd_t_s = msg["step"], float(msg["t_s"])
        if msg["mode"] == "velocity":
            self.v_sp, self.w_sp = float(msg["v_mps"]), float(msg["omega_radps"])
            return
        tau_r, tau_l = (float(t) for t in msg["tau"])  # index 0 is the right wheel
        dt = 0.0 if self.last_torque_wall is None else min(now - self.last_torque_wall, 0.1)
        self.last_torque_wall = now
        # the nominal model: v' = (tau_R + tau_L) / (r m), omega' = R (tau_R - tau_L) / (r (I - m d^2))
        self.v_sp = self.robot.v + (tau_r + tau_l) / (self.r * self.m) * dt
        self.w_sp = self.robot.omega + self.big_r * (tau_r - tau_l) / (self.r * self.yaw) * dt

    def head_state(self) -> list[float]:
        rb = self.robot
        return [rb.x + self.d * math.cos(rb.theta), rb.y + self.d * math.sin(rb.theta), rb.theta, rb.v, rb.omega]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", default=None, help="comma-separated robot ids, e.g. 3,4")
    p.add_argument("--robot", type=int, default=None, help="one robot id (same as --robots ID)")
    p.add_argument("--scenario", required=True, help="the run's scenario file (formation run writes OUT/scenario.toml)")
    p.add_argument("--namespace", required=True)
    p.add_argument("--connect", action="append", default=[])
    args = p.parse_args()
    ids = [args.robot] if args.robot is not None else [int(x) for x in (args.robots or "").split(",") if x]
    if not ids:
        raise SystemExit("bridge_template: give --robots IDS")
    sc = read_scenario(args.scenario, ids)
    role = "plant/" + "-".join(str(r) for r in ids)
    root = f"formation/{args.namespace}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    conf.insert_json5("scouting/multicast/enabled", "false")

    lock = threading.Lock()
    state = {"start": None, "stop": None, "launcher_seen": False, "dropped": 0}
    robots: dict[int, BridgedRobot] = {}

    def unpack(sample: zenoh.Sample) -> dict | None:
        try:
            msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        except (ValueError, msgpack.UnpackException):
            msg = None
        if not isinstance(msg, dict) or msg.get("v") not in ACCEPTED_VERSIONS:
            with lock:
                state["dropped"] += 1  # a real bridge counts these per reason and sender
            return None
        return msg

    def on_cmd(sample: zenoh.Sample) -> None:
        msg = unpack(sample)
        if msg is None:
            return
        try:
            rid = int(str(sample.key_expr).split("/")[-2])
            owner = "leader" if rid == sc_leader else f"agent/{rid}"
            if msg["sender"] != owner or msg["robot"] != rid or msg["mode"] not in ("torque", "velocity"):
                raise ValueError("not this robot's controller")
            with lock:
                if state["start"] is not None and state["stop"] is None:
                    robots[rid].command(msg, time.time())
        except (ValueError, KeyError, TypeError):
            with lock:
                state["dropped"] += 1

    def on_ctl(sample: zenoh.Sample) -> None:
        msg = unpack(sample)
        if msg is None or msg.get("sender") != "launcher":
            return  # start and stop come from the launcher only
        with lock:
            if msg.get("type") == "start" and state["start"] is None:
                state["start"] = msg
            elif msg.get("type") == "stop" and state["stop"] is None:
                state["stop"] = f"stop: {msg.get('reason')}"

    def on_launcher(sample: zenoh.Sample) -> None:
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                state["launcher_seen"] = True
            elif state["launcher_seen"] and state["stop"] is None:
                state["stop"] = "the launcher's token alive/launcher disappeared"

    def on_signal(*_: object) -> None:
        with lock:
            state["stop"] = state["stop"] or "signal"

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    with zenoh.open(conf) as session:
        sc_leader = _leader_id(args.scenario)
        for rid in ids:
            pub = session.declare_publisher(
                f"{root}/robot/{rid}/sensor",
                encoding=zenoh.Encoding("application/msgpack"),
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
            robots[rid] = BridgedRobot(rid, sc["robots"][rid]["pose"], sc["robots"][rid]["model"], pub)
        state["diag_pub"] = session.declare_publisher(f"{root}/diag/{role}")
        subs = [session.declare_subscriber(f"{root}/robot/{rid}/cmd", on_cmd) for rid in ids]
        subs.append(session.declare_subscriber(f"{root}/ctl/*", on_ctl))
        subs.append(session.liveliness().declare_subscriber(f"{root}/alive/launcher", on_launcher, history=True))
        token = session.liveliness().declare_token(f"{root}/alive/{role}")  # last: the subscriptions are known
        while state["start"] is None and state["stop"] is None:
            time.sleep(0.01)
        if state["start"] is not None:
            _run(state, lock, robots, role, sc)
        token.undeclare()
        for s in subs:
            s.undeclare()
    return 0


def _leader_id(path: str) -> int:
    with open(path, "rb") as f:
        return int(tomllib.load(f)["leader"]["id"])


def _run(state: dict, lock: threading.Lock, robots: dict[int, BridgedRobot], role: str, sc: dict) -> None:
    start = state["start"]
    t0 = float(start["t0_wall_s"])
    physics_hz = int(start.get("physics_hz", sc["physics_hz"]))  # version 2 start: its rates and duration
    sensor_hz = int(start.get("sensor_hz", sc["sensor_hz"]))
    duration_s = float(start.get("duration_s", sc["duration_s"]))
    end_wall = t0 + round(duration_s * physics_hz) / physics_hz
    period = 1.0 / sensor_hz
    k, last, braked_at = 0, t0, None
    diag, next_diag = Diag(state["diag_pub"], role, t0), t0 + 1.0
    while True:
        due = t0 + k * period
        time.sleep(max(0.0, due - time.time()))
        now = time.time()
        with lock:
            if state["stop"] is None and now >= end_wall:
                state["stop"] = "end of run"
            for rb in robots.values():
                stale = rb.cmd_t_s is None or now - (t0 + rb.cmd_t_s) > sc["command_timeout_s"]
                if stale and not rb.was_stale and rb.cmd_t_s is not None and state["stop"] is None:
                    rb.watchdog_brakes += 1
                rb.was_stale = stale
                if state["stop"] is not None or stale:
                    rb.robot.set_velocity(0.0, 0.0)  # brake: the watchdog, or the run is over
                else:
                    rb.robot.set_velocity(rb.v_sp, rb.w_sp)
                rb.robot.step(max(0.0, now - last))
                t_s = now - t0  # the instant the state is measured
                if state["stop"] is None and t_s >= 0:
                    rb.seq += 1
                    msg = {"v": SCHEMA_VERSION, "type": "sensor", "sender": role, "seq": rb.seq, "sent_s": time.time(),
                           "robot": rb.id, "step": floor_step(t_s, physics_hz), "t_s": t_s,
                           "state": rb.head_state()}  # fmt: skip
                    rb.pub.put(msgpack.packb(msg, use_bin_type=True))
                    rb.samples_published += 1
            last = now
            done = state["stop"] is not None and now - (braked_at or now) >= BRAKE_HOLD_S
            if now >= next_diag or done:
                diag.publish(robots, state, braked_at or now, final=done)
                next_diag = now + 1.0
            if state["stop"] is not None:
                braked_at = braked_at or now
                if done:
                    brakes = ", ".join(f"robot {rb.id} {rb.watchdog_brakes}" for rb in robots.values())
                    print(f"bridge_template: {role} braked and done ({state['stop']}; {state['dropped']} dropped;"
                          f" watchdog brakes: {brakes})")  # fmt: skip
                    time.sleep(0.2)  # the final diag's time to leave before the session closes
                    return
        k += 1


class Diag:
    """``diag/<role>``: free-form counters (the contract's ``diag`` message: ``role`` and ``body``)."""

    def __init__(self, pub, role: str, t0: float):
        self.pub, self.role, self.t0, self.seq = pub, role, t0, 0

    def publish(self, robots: dict[int, BridgedRobot], state: dict, until: float, final: bool) -> None:
        elapsed = until - self.t0
        rate = {rb.id: rb.samples_published / elapsed if elapsed > 0 else None for rb in robots.values()}
        body = {
            "role": self.role,
            "kind": "bridge-template",
            "robots": {str(r): {"samples_published": robots[r].samples_published, "achieved_sensor_hz": hz,
                                "watchdog_trips": robots[r].watchdog_brakes} for r, hz in rate.items()},
            "samples_published": sum(rb.samples_published for rb in robots.values()),
            "achieved_sensor_hz": None if None in rate.values() else min(rate.values()),
            "watchdog_trips": sum(rb.watchdog_brakes for rb in robots.values()),
            "dropped": state["dropped"],
            "stop_reason": state["stop"],
            "final": final,
        }  # fmt: skip
        self.seq += 1
        msg = {"v": SCHEMA_VERSION, "type": "diag", "sender": self.role, "seq": self.seq, "sent_s": time.time(),
               "role": self.role, "body": body}  # fmt: skip
        self.pub.put(msgpack.packb(msg, use_bin_type=True))


if __name__ == "__main__":
    raise SystemExit(main())
