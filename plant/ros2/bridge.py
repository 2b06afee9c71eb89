"""``formation bridge ros2``: the team's robot side for ROS 2 robots over rmw_zenoh (wire contract v2).

One process for any number of robots; its role is ``plant/<ids joined by ->``, the role ``formation
run --bridge IDS`` waits for. Two Zenoh sessions: the team's (``--connect``, as every process of the
team) and the ROS 2 graph's (``--ros-connect``, by default rmw_zenoh's router on this host). Per robot
a :class:`~.bridge_ros_side.Ros2RobotLink` (node ``formation_bridge`` in the robot's namespace: odom in,
cmd_vel out) and, on the team side:

- every odometry sample (or motion-capture pose) becomes a ``sensor`` message as it arrives, in the world
  frame at the head point, stamped with the odometry's own stamp (``t_s`` relative to ``t0_wall_s``,
  ``step = floor(t_s * physics_hz)``), at most one per sensor period;
- a ``cmd`` in velocity mode is sent on as a twist at once and then held at the command rate; a
  torque-mode command is refused and counted (a ROS base takes velocities);
- the robot is braked (zero twist, held at the command rate) when its newest command is stale (older than
  the scenario's ``[plant] command_timeout_ms``), when its odometry stops (reported: event and diag), and,
  for every robot and for the rest of the run, on ``ctl/stop``, at the end of the run, when the
  launcher's token ``alive/launcher`` disappears, and on SIGINT/SIGTERM. The process then holds the
  brake for ``--brake-hold`` s and exits; the robot's own cmd_vel timeout keeps it at rest.

Its diag (``diag/<role>`` at 1 Hz and once more at the end with ``"final": true``, ``OUT/diag/<role
file>.json`` at exit) carries the figures of :mod:`.bridge_stats`, which fill metrics.json's ``realtime``
for a bridged run (a launcher that did not start the bridge collects them over Zenoh).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from functools import partial
from typing import Any

from formation.errors import BadInput
from formation.net import wire_checks
from formation.net.shell import ProcessShell, role_file, setup_logging
from formation.net.wire import Envelope, WireError
from formation.schedule import Schedule

from .bridge_frames import HeadState, Pose2D, axle_from_head
from .bridge_logic import APPLIED, TORQUE_REFUSED, BrakeLatch, CommandHold, LatencyMatch, OdomWatch, SampleGate
from .bridge_options import Ros2BridgeOptions
from .bridge_ros_side import Ros2RobotLink
from .bridge_stats import RobotFigures, process_realtime
from .node import Ros2Context

log = logging.getLogger("formation.bridge")

DIAG_PERIOD_S = 1.0
FINAL_DIAG_FLUSH_S = 0.2  # the final diag's time to leave before the session closes
EVENTS_KEPT = 200


class Ros2Bridge:
    """The bridge's state and its three inputs: odometry (ROS threads), commands (team threads), the loop."""

    def __init__(self, shell: ProcessShell, ros: Ros2Context, opts: Ros2BridgeOptions):
        self.shell = shell
        self.opts = opts
        s = shell.scenario
        for r in opts.robots:
            if r not in s.robot_ids:
                raise BadInput(f"--robots: robot {r} is not in {s.source} (robots: {', '.join(map(str, s.robot_ids))})")
        self.leader_id = s.leader.id
        self.sched = Schedule.of(s)  # the run's timetable (a version 2 start's rates replace it)
        self.physics_hz, self.sensor_hz, self.control_hz = self.sched.physics_hz, s.rates.sensor_hz, s.rates.control_hz
        self.end_step = self.sched.total_steps
        self.command_timeout_s = s.plant.command_timeout_ms / 1000.0
        self.t0: float | None = None
        self.started_wall: float | None = None
        self.created_wall = time.time()
        self.latch = BrakeLatch()
        self.launcher_seen = False
        self.launcher_lost = False
        self.events: list[dict[str, Any]] = []
        self.ros_rejected: dict[str, int] = {}
        self._lock = threading.Lock()
        self._start_fields: dict[str, Any] | None = None
        self.gates = {r: SampleGate(self.physics_hz, self.sensor_hz, self.end_step) for r in opts.robots}
        self.holds = {r: CommandHold(self.command_timeout_s) for r in opts.robots}
        self.matches = {r: LatencyMatch() for r in opts.robots}
        self.figures = {r: RobotFigures(self.sensor_hz) for r in opts.robots}
        self.watches: dict[int, OdomWatch] = {}
        self.last_twist_s = dict.fromkeys(opts.robots, 0.0)
        self.brakes: dict[str, int] = {}
        self.torque_warned: set[int] = set()
        bus = shell.bus
        self.send_sensor = {r: bus.publisher(bus.keys.sensor(r)) for r in opts.robots}
        self.send_diag = bus.publisher(bus.keys.diag(shell.role), realtime=False)
        for r in opts.robots:
            bus.subscribe(bus.keys.cmd(r), "cmd", partial(self._on_cmd, r))
        bus.subscribe(bus.keys.start, "start", self._on_start)
        bus.watch_alive(self._on_alive)
        self.links: dict[int, Ros2RobotLink] = {}
        for r in opts.robots:
            d = s.params(r).head_offset_m
            origin = axle_from_head(Pose2D(*s.initial_pose(r)), d)
            self.links[r] = Ros2RobotLink(
                ros,
                r,
                opts.namespace(r),
                origin=origin,
                head_offset_m=d,
                twist=opts.twist,
                pose_source=opts.pose_source,
                mocap_topic=opts.mocap_topic,
                on_state=partial(self._on_state, r),
            )

    # ------------------------------------------------------------ inputs (Zenoh threads)
    def _on_start(self, env: Envelope, fields: dict[str, Any]) -> None:
        with self._lock:
            self._start_fields = dict(fields)

    def _on_alive(self, role: str, up: bool) -> None:
        if role != "launcher":
            return
        with self._lock:
            if up:
                self.launcher_seen = True
            elif self.launcher_seen:
                self.launcher_lost = True

    def _on_state(self, robot: int, state: HeadState) -> None:
        """An odometry sample (or pose) of ``robot``, already in the world frame at the head point."""
        now = time.time()
        with self._lock:
            watch = self.watches.get(robot)
            if watch is not None:
                watch.arrived(now)
            if self.t0 is None:
                return
            admitted = self.gates[robot].admit(state.t_s, self.t0)
            if admitted is None:
                return
            step, t_s = admitted
            head = [state.x, state.y, state.theta, state.v, state.omega]
            fields = {"robot": robot, "step": step, "t_s": t_s, "state": head}
            self.send_sensor[robot]("sensor", fields)
            sent = time.time()
            self.matches[robot].published(step, state.t_s, sent)
            self.figures[robot].published(state.t_s, sent)

    def _on_cmd(self, robot: int, env: Envelope, fields: dict[str, Any]) -> None:
        now = time.time()
        key = self.shell.bus.keys.cmd(robot)
        with self._lock:
            try:
                wire_checks.check_sender(key, env.sender, self.leader_id)
                wire_checks.check_stamp("cmd", fields, self.physics_hz)
                if self.t0 is not None:
                    latest = wire_checks.latest_allowed_step(
                        "wall", self.physics_hz, self.sched.control_steps, t0_wall_s=self.t0, now_wall_s=now
                    )
                    wire_checks.check_not_future(fields["step"], latest)
            except WireError as exc:
                self.shell.bus.reject(str(exc.reason.value), f"{key} from {env.sender}: {exc.detail}")
                return
            if self.t0 is None or self.latch.tripped:
                return  # before the start nothing moves; after a stop nothing moves again
            hold = self.holds[robot]
            if hold.is_stale_on_arrival(fields, now, self.t0):
                self.figures[robot].commands_stale += 1
            outcome = hold.offer(fields)
            if outcome == TORQUE_REFUSED and robot not in self.torque_warned:
                self.torque_warned.add(robot)
                self._event(
                    f"robot {robot}: torque-mode commands refused (a ROS base takes velocities: "
                    'the scenario needs [agent] command = "velocity"); the robot stays braked'
                )
            if outcome != APPLIED or self.watches[robot].silent:
                return
            sp = hold.setpoint(now, self.t0)
            if sp is None:
                return
            self.links[robot].send_velocity(*sp)
            sent = time.time()
            self.last_twist_s[robot] = sent
            answered = self.matches[robot].answered(fields["step"], now)
            if answered is not None:
                self.figures[robot].answered(answered[0], answered[1], now, sent)

    # ------------------------------------------------------------ the loop (main thread)
    def _event(self, text: str) -> None:
        """Called with the lock held."""
        t_s = time.time() - self.t0 if self.t0 is not None else 0.0
        log.warning("t = %.3f s: %s", t_s, text)
        if len(self.events) < EVENTS_KEPT:
            self.events.append({"t_s": t_s, "text": text})

    def _brake(self, robot: int, why: str) -> None:
        self.links[robot].brake()
        self.last_twist_s[robot] = time.time()
        self.brakes[why] = self.brakes.get(why, 0) + 1

    def _begin(self, t0: float) -> None:
        with self._lock:
            self.t0 = t0
            self.started_wall = time.time()
            f = self._start_fields or {}
            if "duration_s" in f and "physics_hz" in f:  # version 2 start: its duration and rates rule
                self.physics_hz = int(f["physics_hz"])
                self.sensor_hz = int(f.get("sensor_hz", self.sensor_hz))
                self.control_hz = int(f.get("control_hz", self.control_hz))
                hz = {"physics_hz": self.physics_hz, "sensor_hz": self.sensor_hz, "control_hz": self.control_hz}
                rates = dataclasses.replace(self.shell.scenario.rates, **hz)
                self.sched = Schedule.of_rates(rates, self.sched.ticks)  # its steps; the end: end_step, below
                self.end_step = round(float(f["duration_s"]) * self.physics_hz)
                for g in self.gates.values():
                    g.physics_hz, g.sensor_hz, g.end_step = self.physics_hz, self.sensor_hz, self.end_step
            self.watches = {r: OdomWatch(self.opts.odom_timeout_s, max(t0, time.time())) for r in self.opts.robots}

    def _tick(self, now: float, period_s: float) -> None:
        """One command period: latch the run-level brake reasons, then brake or hold every robot."""
        with self._lock:
            if self.shell.stopping:
                reason = self.shell.stop_reason or "stop"
            elif self.launcher_lost:
                reason = "the launcher's token alive/launcher disappeared (team lost)"
            elif now >= self.t0 + self.end_step / self.physics_hz:
                reason = "end of run"
            else:
                reason = None
            if reason is not None and self.latch.trip(reason, now):
                self._event(f"every robot braked: {reason}")
            for r in self.opts.robots:
                running = now >= self.t0 and not self.latch.tripped  # after the run, silence is no news
                change = self.watches[r].update(now) if running else None
                if change == "silent":
                    self._event(f"robot {r}: odometry stopped (nothing for {self.opts.odom_timeout_s:g} s): braked")
                elif change == "back":
                    self._event(f"robot {r}: odometry back")
                if self.latch.tripped:
                    self._brake(r, "run_over")
                elif self.watches[r].silent:
                    self._brake(r, "odom_silent")
                else:
                    sp = self.holds[r].setpoint(now, self.t0)
                    if sp is None:
                        self._brake(r, "no_fresh_command")
                    elif now - self.last_twist_s[r] >= 0.9 * period_s:  # no fresh command went out: hold it
                        self.links[r].send_velocity(*sp)
                        self.last_twist_s[r] = now

    def run(self, t0: float) -> None:
        self._begin(t0)
        period_s = 1.0 / self.control_hz
        wait = t0 - time.time()
        if wait > 0:
            self.shell.inbox.drain(wait)  # returns early on a stop
        next_tick = time.time()
        next_diag = next_tick + DIAG_PERIOD_S
        while True:
            now = time.time()
            self._tick(now, period_s)
            if now >= next_diag:
                self.send_diag("diag", {"role": self.shell.role, "body": self.diagnostics()})
                next_diag = now + DIAG_PERIOD_S
            if self.latch.tripped and now - self.latch.since_wall_s >= self.opts.brake_hold_s:
                return
            next_tick += period_s
            if next_tick < now:
                next_tick = now + period_s
            time.sleep(max(0.0, next_tick - time.time()))

    # ------------------------------------------------------------ reporting
    def diagnostics(self) -> dict[str, Any]:
        with self._lock:
            elapsed = time.time() - self.started_wall if self.started_wall is not None else None
            if self.latch.since_wall_s is not None and self.started_wall is not None:
                elapsed = self.latch.since_wall_s - self.started_wall
            trips = sum(h.counters["watchdog_trips"] for h in self.holds.values())
            robots = {}
            for r, link in self.links.items():
                h, w, g = self.holds[r], self.watches.get(r), self.gates[r]
                robots[str(r)] = {
                    **self.figures[r].summary(elapsed),
                    **link.diag(),
                    "commands_applied": h.counters["applied"],
                    "commands_older": h.counters["older"],
                    "commands_torque_refused": h.counters["torque_refused"],
                    "watchdog_trips": h.counters["watchdog_trips"],
                    "odom_silent": bool(w and w.silent),
                    "odom_silences": w.silences if w else 0,
                    "samples_thinned": g.counters["thinned"],
                    "samples_not_newer": g.counters["not_newer"],
                    "namespace": link.node.namespace,
                }
            end_s = self.end_step / self.physics_hz
            if self.latch.reason == "end of run":
                sim_time_s = end_s  # the run's end, as the emulator reports it (the launcher checks it)
            elif self.latch.since_wall_s is not None and self.t0 is not None:
                sim_time_s = min(end_s, max(0.0, self.latch.since_wall_s - self.t0))
            else:
                sim_time_s = max(0.0, time.time() - self.t0) if self.t0 is not None else 0.0
            return {
                "role": self.shell.role,
                "clock": "wall",
                "kind": "ros2-bridge",
                "sim_time_s": sim_time_s,
                "cpu_s": time.process_time(),  # CPU of this process (every thread, start-up included)
                "wall_s": time.time() - self.created_wall,
                "stop_reason": self.latch.reason,
                "robots": robots,
                **process_realtime(self.figures, elapsed, trips),
                "brakes": dict(self.brakes),
                "brake_reason": self.latch.reason,
                "launcher_token_seen": self.launcher_seen,
                "rejected": {str(k): v for k, v in self.shell.bus.rejected.items()},
                "events": list(self.events),
            }

    def close(self) -> None:
        for link in self.links.values():
            link.close()


def main(opts: Ros2BridgeOptions) -> int:
    """Run the bridge until the end of the run (or a stop, the team's loss, a signal); the exit code."""
    from .session import open_session

    setup_logging(opts.role)
    with ProcessShell(opts.role, opts.process) as shell:  # the scenario is read before any session opens
        ros_session = open_session(opts.ros_connect, opts.ros_listen, opts.ros_zenoh_config)
        bridge = None
        try:
            bridge = Ros2Bridge(shell, Ros2Context(ros_session, opts.ros_domain), opts)
            log.info(
                "%s: robots %s over ROS 2 domain %d (%s), pose from %s, cmd_vel %s",
                opts.role, ",".join(map(str, opts.robots)), opts.ros_domain,
                ", ".join(opts.namespace(r) for r in opts.robots), opts.pose_source, opts.twist,
            )  # fmt: skip
            start = shell.wait_start()
            if start is None:
                return 0
            bridge.run(start.t0_wall_s)
            bridge.send_diag("diag", {"role": opts.role, "body": {**bridge.diagnostics(), "final": True}})
            time.sleep(FINAL_DIAG_FLUSH_S)  # a launcher that did not start this bridge reads it from here
            log.info("%s done: %s", opts.role, bridge.latch.reason)
            return 1 if bridge.launcher_lost and not shell.stopping else 0
        finally:
            if bridge is not None:
                shell.write_json(f"diag/{role_file(opts.role)}.json", bridge.diagnostics())
                bridge.close()
            ros_session.close()
