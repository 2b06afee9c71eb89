"""``formation plant``: the real-time robot emulator, one implementation of the wire contract.

Emulates every robot of the scenario (or those of ``--robots``) with fixed-step physics. Publishes
each robot's sensor message at ``sensor_hz``, applies the latest command with zero-order hold
(torques saturated at the robot's limit; velocity commands through an inner motor loop), and
brakes a robot to rest when no fresh command came for ``command_timeout_ms`` (the watchdog).
At the end of the run, on ``stop`` and when the launcher is gone (its token or its pipe), it halts:
every robot brakes to rest (:meth:`PlantCore.halt`) and no command starts it again. The emulated
robots exist only in this process, so the braking after the last step runs in simulated time,
unpaced, before the process exits; ``halted``, ``halted_at_s`` and ``at_rest_s`` in its
diagnostics say what happened.

- wall clock: simulated time is locked to the real clock (t = wall - t0). The loop wakes at every
  sensor instant and whenever a command arrives; it integrates up to the command's arrival
  before applying it, and catches up after a late wake-up (counted as an overrun when later than
  one sensor period).
- lockstep: the plant owns the clock. At each control tick it publishes the sensor samples and a
  ``clock`` message, then waits until every robot's command for that tick has arrived.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from formation.errors import BadInput, Diverged, LockstepTimeout, PlantDiverged
from formation.messages import WheelCommand
from formation.net import wire
from formation.net.inbox import Arrival
from formation.net.shell import Kind, ProcessShell, role_file, setup_logging
from formation.options import PlantOptions
from formation.results import Rows
from formation.schedule import Schedule
from formation.spool import HEAP_TRIMMER, SpooledRows, remove_spool, spool_dir
from formation.stats import LIVE_WINDOW, newest, percentile
from formation.team import PlantCore

log = logging.getLogger("formation.plant")

DIAG_PERIOD_S = 1.0
END_OF_RUN = "end of the run"
PUBLISHED_KEPT = 4096  # sensor steps whose publication instant is kept for loop-latency matching


class PlantProcess:
    """The emulator: a :class:`PlantCore` fed commands from the bus, publishing its robots' samples."""

    def __init__(self, shell: ProcessShell, robots: tuple[int, ...] | None, ground_truth: Path | None):
        self.shell = shell
        s = shell.scenario
        self.core = PlantCore(s, robots)
        if shell.clock == "lockstep" and set(self.core.robots) != set(s.robot_ids):
            raise BadInput("lockstep needs one plant emulating every robot (it owns the clock); drop --robots")
        self.core.on_apply = self._on_apply
        self.robots = self.core.robots
        self.sched = Schedule.of(s)
        self.lockstep_timeout_s = shell.options.lockstep_timeout_s
        self.ground_truth_path = ground_truth
        bus = shell.bus
        self.send_sensor = {r: bus.publisher(bus.keys.sensor(r)) for r in self.robots}
        self.send_clock = bus.publisher(bus.keys.clock)
        self.send_diag = bus.publisher(bus.keys.diag(shell.role), realtime=False)
        for r in self.robots:
            bus.subscribe(bus.keys.cmd(r), "cmd", shell.inbox.handler(Kind.CMD, r))
        # the ground truth at the sensor rate, spooled to files under the out dir (OUT/.spool/plant-<pid>/,
        # or beside the .npz): the process's memory stays flat however long the run (formation/spool.py)
        out = shell.options.out or (ground_truth.parent if ground_truth is not None else None)
        self.spool = spool_dir(out, shell.role) if ground_truth is not None else None
        samples = self.sched.sensor_samples + 1
        self.gt_t = self._rows((), samples, "time")
        self.gt_states = self._rows((len(self.robots), 5), samples, "states")
        self.published_wall: dict[int, float] = {}  # sensor step -> wall time it went out
        self.loop_latency_ms: deque[float] = deque(maxlen=200_000)
        self.lateness_ms: deque[float] = deque(maxlen=200_000)
        self.overruns = 0
        self.samples_published = 0
        self._events_logged = 0
        self.run_end_s: float | None = None  # simulated time the run ended (before the final braking)
        self.diverged: dict[str, Any] | None = None

    def _rows(self, shape: tuple[int, ...], capacity: int, name: str) -> Rows | SpooledRows:
        if self.spool is None:  # no ground truth recorded: never filled
            return Rows(shape, 1)
        return SpooledRows(shape, capacity, self.spool / f"{name}.f64")

    # ------------------------------------------------------------ shared pieces
    def _publish_samples(self) -> None:
        bad = self.core.diverged()
        if bad:
            raise PlantDiverged(
                f"plant: the state of robot(s) {', '.join(map(str, bad))} is no longer finite (or beyond "
                f"the wire's ranges) at t = {self.core.t_s:.3f} s: the control went unstable (see the "
                "robots' last commands); stopping the run",
                robot=bad[0],
                t_s=self.core.t_s,
                what="state",
            )
        now = time.time()
        self.published_wall[self.core.step] = now
        if len(self.published_wall) > PUBLISHED_KEPT:  # keep only recent steps for latency matching
            for old in sorted(self.published_wall)[: PUBLISHED_KEPT // 2]:
                del self.published_wall[old]
        for r in self.robots:
            self.send_sensor[r]("sensor", wire.sensor_fields(self.core.sample(r)))
        self.samples_published += 1
        if self.ground_truth_path is not None:
            self.gt_t.append(self.core.t_s)
            self.gt_states.append(self.core.states)  # copied into the row

    def _receive(self, arrival: Arrival) -> int | None:
        """Hand a command to the core; returns its robot (None when it was dropped as bad)."""
        # A command naming another robot than its key never gets here (the bus's admission refused it
        # as wrong_robot). A step beyond this plant's own is checked here again: in lockstep admission
        # already allows none, but in wall clock it allows a control period of clock offset, and a
        # command answers a sample this plant already published, so a later one would block the real
        # commands of that period (the robot ignores commands older than the newest it applied).
        robot, fields = arrival.sender, arrival.fields
        if fields["step"] > self.core.step:
            sender = arrival.envelope.sender if arrival.envelope is not None else None
            self.shell.bus.reject(
                wire.Reason.FUTURE_STEP,
                f"cmd for robot {robot} with step {fields['step']}, the plant is at {self.core.step}",
                sender,
            )
            return None
        self.core.receive_command(wire.command_from(fields))
        return robot

    def _on_apply(self, robot: int, cmd: WheelCommand) -> None:
        # loop latency: the sample a command answers went out -> the command takes effect here (wall)
        sent = self.published_wall.get(cmd.step)
        if sent is not None and self.shell.clock == "wall":
            self.loop_latency_ms.append((time.time() - sent) * 1000.0)

    def _log_events(self) -> None:
        for ev in self.core.events[self._events_logged :]:
            log.warning("t = %.3f s: %s", ev["t_s"], ev["text"])
        self._events_logged = len(self.core.events)

    def diagnostics(self, elapsed_wall: float | None = None, window: int | None = None) -> dict[str, Any]:
        """The plant's figures; latency figures over the ``window`` newest values (None: all kept)."""
        lat = newest(self.lateness_ms, window)
        loop = newest(self.loop_latency_ms, window)
        return {
            "role": self.shell.role,
            "clock": self.shell.clock,
            "robots": list(self.robots),
            "sim_time_s": self.run_end_s if self.run_end_s is not None else self.core.t_s,
            "stop_reason": self.shell.stop_reason,
            "launcher_lost": self.shell.launcher_lost,
            "diverged": self.diverged,
            "samples_published": self.samples_published,
            "achieved_sensor_hz": (self.samples_published / elapsed_wall) if elapsed_wall else None,
            "overruns": self.overruns,
            "lateness_ms_p50": percentile(lat, 50),
            "lateness_ms_p99": percentile(lat, 99),
            "lateness_ms_max": max(lat) if lat else None,
            "loop_latency_ms_p50": percentile(loop, 50),
            "loop_latency_ms_p99": percentile(loop, 99),
            "loop_latency_ms_max": max(loop) if loop else None,
            "rejected": dict(self.shell.bus.rejected),
            "rejected_by_sender": self.shell.bus.rejected_by_sender(),
            **self.core.diagnostics(),
        }

    # ------------------------------------------------------------ lockstep
    def run_lockstep(self) -> None:
        """The plant owns the clock: at each instant of the schedule publish the samples, then (at a
        tick) the clock, and wait for every robot's command of the tick."""
        sched, core = self.sched, self.core
        for instant in sched.instants():
            core.advance(instant.step - core.step)
            self.shell.bus.admission.known_step(core.step)  # before the messages that let commands of it come
            self._log_events()
            if self.shell.stopping:
                return
            if instant.sensor:
                self._publish_samples()
            if instant.control:
                HEAP_TRIMMER.maybe()
                if not sched.samples_are_clock:
                    self.send_clock("clock", {"step": core.step, "t_s": core.t_s})
                self._wait_commands(core.step)
        core.advance(sched.total_steps - core.step)
        self._log_events()

    def _wait_commands(self, step: int) -> None:
        """Block until every robot's command made at ``step`` arrived, and give them to the core
        (which applies them, or delays or drops them if the actuation channel has faults)."""
        timeout = self.lockstep_timeout_s
        deadline = time.monotonic() + timeout
        missing = set(self.robots)
        while missing:
            if self.shell.stopping:
                return
            left = deadline - time.monotonic()
            if left <= 0:
                raise LockstepTimeout(
                    f"plant: no command for step {step} (t = {self.core.t_s:.3f} s) from robot(s) "
                    f"{', '.join(str(r) for r in sorted(missing))} after {timeout:g} s"
                )
            for arrival in self.shell.inbox.drain(min(left, 0.5), want=len(missing)):
                robot = self._receive(arrival)
                if robot is not None and arrival.fields["step"] == step:
                    missing.discard(robot)

    # ------------------------------------------------------------ wall clock
    def run_wall(self, t0: float) -> None:
        """Simulated time locked to the wall clock (t = wall - t0), samples at the schedule's instants."""
        sched, core = self.sched, self.core
        hz = sched.physics_hz
        period_s = sched.sensor_period_s
        wait = t0 - time.time()
        if wait > 0:
            time.sleep(wait)
        after_end = sched.total_steps + 1  # no sample is due any more
        samples: Iterator[int] = sched.sensor_instants()
        next(samples)  # step 0: published below, at t0
        next_diag = time.time() + DIAG_PERIOD_S

        def advance_to(target: int) -> None:
            nonlocal next_sensor
            while core.step < target:
                core.advance(min(next_sensor, target) - core.step)
                if core.step == next_sensor:
                    self._publish_samples()
                    late = time.time() - (t0 + core.step / hz)
                    self.lateness_ms.append(late * 1000.0)
                    if late > period_s:
                        self.overruns += 1
                    next_sensor = next(samples, after_end)

        self._publish_samples()  # step 0 goes out at t0
        self.lateness_ms.append((time.time() - t0) * 1000.0)
        next_sensor = next(samples, after_end)
        while core.step < sched.total_steps and not self.shell.stopping:
            items = self.shell.inbox.drain(t0 + next_sensor / hz - time.time())
            for arrival in sorted(items, key=lambda a: a.time_s):
                # integrate up to the instant the command arrived, then let it take effect
                advance_to(min(int((arrival.time_s - t0) * hz), sched.total_steps))
                self._receive(arrival)
            now = time.time()
            advance_to(min(int((now - t0) * hz), sched.total_steps))
            self._log_events()
            if now >= next_diag:
                self.send_diag("diag", {"role": self.shell.role, "body": self.diagnostics(now - t0, LIVE_WINDOW)})
                next_diag = now + DIAG_PERIOD_S
                HEAP_TRIMMER.maybe()

    # ------------------------------------------------------------ ending
    def halt(self, reason: str, max_s: float = 3.0) -> None:
        """Brake every robot to rest (at most ``max_s`` of simulated time) and hold them: the end."""
        core = self.core
        if self.run_end_s is None:
            self.run_end_s = core.t_s
        self._log_events()
        core.halt(reason)
        if reason == END_OF_RUN:  # the normal end is no warning
            self._events_logged = len(core.events)
        end = core.step + int(max_s * core.physics_hz)
        while core.at_rest_s is None and core.step < end and core.diverged() == []:
            core.advance(min(10, end - core.step))
        self._log_events()
        if core.at_rest_s is not None:
            log.info("robots at rest %.3f s after the halt (%s)", core.at_rest_s - core.halted_at_s, reason)
        else:
            log.warning("robots not at rest %.1f s after the halt (%s)", max_s, reason)

    def save(self, elapsed_wall: float | None) -> None:
        if self.ground_truth_path is not None:
            self.ground_truth_path.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(
                self.ground_truth_path,
                time=self.gt_t.array(),  # (samples,) s
                states=self.gt_states.array(),  # (samples, robots, 5): a view of the spool file, streamed
                robot_ids=np.array(self.robots),
            )
            remove_spool(self.spool)
        self.shell.write_json(f"diag/{role_file(self.shell.role)}.json", self.diagnostics(elapsed_wall))


def main(options: PlantOptions) -> int:
    """Run the emulator until the end of the run; returns the exit code."""
    setup_logging("plant")
    role = options.role
    with ProcessShell(role, options.process) as shell:
        plant = PlantProcess(shell, options.robots, options.ground_truth)
        start_wall = None
        try:
            start = shell.wait_start()
            if start is None:
                return 0
            start_wall = start.t0_wall_s if shell.clock == "wall" else time.time()
            try:
                if shell.clock == "lockstep":
                    plant.run_lockstep()
                else:
                    plant.run_wall(start.t0_wall_s)
            except Diverged as exc:
                plant.diverged = exc.as_dict()
                plant.halt(f"diverged: {exc}")
                raise
            log.info("plant done at t = %.3f s (%s)", plant.core.t_s, shell.stop_reason or "end of run")
            # stopped by a signal: the teardown is waiting, brake for at most a second of simulated time
            signalled = shell.stop_reason in ("SIGINT", "SIGTERM")
            plant.halt(shell.stop_reason or END_OF_RUN, max_s=1.0 if signalled else 3.0)
            return 0
        finally:
            plant.save(time.time() - start_wall if start_wall else None)
