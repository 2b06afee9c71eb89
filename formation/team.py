"""The three kinds of participant of a run, as plain objects that exchange messages.

- :class:`PlantCore`: the robots' hardware (dynamics, disturbances, torque limits, the command
  watchdog). Knows nothing of graphs or controllers.
- :class:`FollowerCore`: one follower's on-board computer: its own sensor samples and the shared
  states of the robots it hears from in, wheel torques and its own shared state out.
- :class:`LeaderCore`: drives the leader robot along its reference and shares its state and u_n.

Each participant *receives* messages as they arrive (``receive_*``) and acts at its own instants
(``step``). Network faults are injected inside the receiver, where a message is received: every
participant owns a :class:`~formation.faults.FaultInjector` that decides when (and whether) a
received message becomes visible. The in-process simulation wires these objects together directly;
the networked processes feed them the very same messages from Zenoh. Identical inputs in the same
per-link order give bit-identical outputs, which is what makes a lockstep run over the network
equal to the in-process simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controllers import LawOutput, make_law
from .faults import FaultInjector
from .formation_error import local_formation_error
from .messages import NO_PATH, NO_STATE, SensorSample, SharedState, WheelCommand
from .reference import leader_acceleration
from .robot import ParamArrays, head_velocity, rk4_step, torques_for_acceleration
from .scenario import Scenario

VELOCITY_LOOP_GAIN = 50.0  # rad/s: bandwidth of the emulated motor controller for velocity commands
_DISTURBANCE_BLOCK = 1024  # physics steps of disturbance drawn at once (per robot)
_ZERO2 = np.zeros(2)
# Nominal message sizes (bytes) for the fault model's rate limit; fixed so that the in-process
# simulation and the networked run see the same serialisation times.
SIZE_BYTES = {"sensor": 120, "actuation": 110, "share": 200}


def _event(events: list[dict[str, Any]], t_s: float, robot: int, kind: str, text: str) -> None:
    events.append({"t_s": t_s, "robot": robot, "kind": kind, "text": text})


class PlantCore:
    """Fixed-step physics for some or all robots of a scenario.

    Each robot's disturbance comes from its own generator seeded with (scenario seed, robot id), so
    a plant emulating a subset of the robots produces the same trajectories for them. Commands go
    through :meth:`receive_command` (faults of the actuation channel apply there) and are held
    (zero-order hold); a robot whose last command is older than ``command_timeout_ms`` of simulated
    time gets zero torques until the next one (the watchdog, the last line of defence).
    """

    def __init__(self, scenario: Scenario, robots: tuple[int, ...] | None = None):
        self.scenario = scenario
        self.robots = tuple(robots) if robots is not None else scenario.robot_ids
        for r in self.robots:
            if r not in scenario.robot_ids:
                raise ValueError(f"robot {r} is not in scenario {scenario.name!r} (robots: {scenario.robot_ids})")
        params = [scenario.params(r) for r in self.robots]
        self.params = ParamArrays.stack(params)
        self.physics_hz = scenario.rates.physics_hz
        self.h = 1.0 / scenario.rates.physics_hz
        self.states = np.array([[*scenario.initial_pose(r), 0.0, 0.0] for r in self.robots], dtype=float)
        self.tau = np.zeros((len(self.robots), 2))
        self._bounds = np.array([p.disturbance_bound for p in params])
        self._rngs = [np.random.default_rng([scenario.seed, r]) for r in self.robots]
        self._block = np.zeros((0, len(self.robots), 3))
        self._block_pos = 0
        self.step = 0
        self._row = {r: k for k, r in enumerate(self.robots)}
        self._velocity_targets: dict[int, tuple[float, float]] = {}  # row -> (v_mps, omega_radps)
        self.injector = FaultInjector(scenario.network, scenario.seed)
        self.watchdog_steps = max(1, int(round(scenario.plant.command_timeout_ms / 1000.0 * scenario.rates.physics_hz)))
        self.last_command_step = np.zeros(len(self.robots), dtype=np.int64)
        self.last_applied = np.full(len(self.robots), -1, dtype=np.int64)  # step of the sample answered
        self.zeroed = np.zeros(len(self.robots), dtype=bool)
        self.watchdog_trips = {r: 0 for r in self.robots}
        self.commands_applied = {r: 0 for r in self.robots}
        self.commands_stale = {r: 0 for r in self.robots}
        self.events: list[dict[str, Any]] = []
        self.on_apply = None  # optional callback(robot, command) after a command takes effect

    def _refill(self) -> None:
        block = np.empty((_DISTURBANCE_BLOCK, len(self.robots), 3))
        for k, (rng, b) in enumerate(zip(self._rngs, self._bounds)):
            block[:, k, :] = rng.uniform(-b, b, size=(_DISTURBANCE_BLOCK, 3))
        self._block, self._block_pos = block, 0

    # ------------------------------------------------------------ commands
    def receive_command(self, cmd: WheelCommand) -> None:
        """A command arrived from robot ``cmd.robot``'s controller (it takes effect when delivered)."""
        if cmd.robot not in self._row:
            raise ValueError(f"robot {cmd.robot} is not emulated here")
        if self.injector.null:
            self._apply(cmd)
            return
        self.injector.receive("actuation", cmd.robot, cmd.robot, cmd.t_s, cmd, SIZE_BYTES["actuation"])
        self._deliver()

    def _deliver(self) -> None:
        for _, _, cmd in self.injector.due(self.t_s):
            self._apply(cmd)

    def _apply(self, cmd: WheelCommand) -> None:
        k = self._row[cmd.robot]
        if cmd.step <= self.last_applied[k]:
            self.commands_stale[cmd.robot] += 1  # an older command overtaken by a newer one
            return
        self.last_applied[k] = cmd.step
        if cmd.mode == "velocity":
            self.set_velocity(cmd.robot, *cmd.velocity)
        else:
            self.set_torques(cmd.robot, cmd.tau)
        self.last_command_step[k] = self.step
        self.commands_applied[cmd.robot] += 1
        if self.zeroed[k]:
            self.zeroed[k] = False
            _event(self.events, self.t_s, cmd.robot, "watchdog_clear", f"robot {cmd.robot}: commands resumed")
        if self.on_apply is not None:
            self.on_apply(cmd.robot, cmd)

    def set_torques(self, robot: int, tau: np.ndarray) -> np.ndarray:
        """Hold ``tau`` (N m) on ``robot`` from now on, saturated at its limit; returns what is applied."""
        k = self._row[robot]
        self._velocity_targets.pop(k, None)
        limit = self.params.max_torque_Nm[k]
        applied = np.array(tau, dtype=float)
        if limit < np.inf:
            applied = np.minimum(np.maximum(applied, -limit), limit)
        self.tau[k] = applied
        return applied

    def set_velocity(self, robot: int, v_mps: float, omega_radps: float) -> None:
        """Track body velocities from now on, as a real robot's motor controller would.

        An inner proportional loop at the physics rate (bandwidth ``VELOCITY_LOOP_GAIN`` rad/s)
        turns the velocity error into wheel torques through Mbar and Bbar (eq. 8).
        """
        self._velocity_targets[self._row[robot]] = (float(v_mps), float(omega_radps))

    def _velocity_torques(self) -> None:
        p = self.params
        for k, (v_d, w_d) in self._velocity_targets.items():
            a_v = VELOCITY_LOOP_GAIN * (v_d - self.states[k, 3])
            a_w = VELOCITY_LOOP_GAIN * (w_d - self.states[k, 4])
            total = p.wheel_radius_m[k] * p.mass_kg[k] * a_v
            diff = p.wheel_radius_m[k] * p.yaw_inertia[k] * a_w / p.half_width_m[k]
            limit = p.max_torque_Nm[k]
            self.tau[k] = np.minimum(np.maximum([0.5 * (total + diff), 0.5 * (total - diff)], -limit), limit)

    def _watchdog(self) -> None:
        late = (self.step - self.last_command_step > self.watchdog_steps) & ~self.zeroed
        if late.any():
            for k in np.nonzero(late)[0]:
                r = self.robots[k]
                if k in self._velocity_targets:
                    self.set_velocity(r, 0.0, 0.0)  # a velocity-commanded robot brakes to a stop
                else:
                    self.set_torques(r, np.zeros(2))
                self.zeroed[k] = True
                self.watchdog_trips[r] += 1
                last_t = self.last_command_step[k] / self.physics_hz
                age_ms = (self.t_s - last_t) * 1000.0
                _event(
                    self.events,
                    self.t_s,
                    r,
                    "watchdog",
                    f"watchdog: robot {r} had no command for {age_ms:.0f} ms; torques zeroed",
                )
                self.events[-1]["last_command_t_s"] = last_t

    # ------------------------------------------------------------ physics
    def advance(self, n_steps: int) -> None:
        """Integrate ``n_steps`` physics steps with the held commands."""
        for _ in range(n_steps):
            if self.injector.pending:
                self._deliver()
            self._watchdog()
            if self._velocity_targets:
                self._velocity_torques()
            if self._block_pos == self._block.shape[0]:
                self._refill()
            delta = self._block[self._block_pos]
            self._block_pos += 1
            self.states = rk4_step(self.states, self.tau, delta, self.params, self.h)
            self.step += 1

    @property
    def t_s(self) -> float:
        # step / rate, never step * h: every participant computes instants this way, so the fault
        # model compares equal times exactly (350 * 0.001 != 350 / 1000 in floating point).
        return self.step / self.physics_hz

    def diverged(self) -> list[int]:
        """Robots whose state is no longer finite (a law gone unstable): a run cannot go on with them."""
        bad = ~np.isfinite(self.states).all(axis=1)
        return [self.robots[k] for k in np.nonzero(bad)[0]]

    def sample(self, robot: int) -> SensorSample:
        """The robot's state now, as its sensors report it (exact: no sensor noise is modelled)."""
        return SensorSample(robot, self.step, self.t_s, self.states[self._row[robot]].copy())

    def diagnostics(self) -> dict[str, Any]:
        return {
            "commands_applied": {str(r): n for r, n in self.commands_applied.items()},
            "commands_stale": {str(r): n for r, n in self.commands_stale.items()},
            "watchdog_trips": {str(r): n for r, n in self.watchdog_trips.items()},
            "links": self.injector.counters(),
            "events": self.events[-200:],
        }


@dataclass
class FollowerStep:
    """Everything one control step of a follower produced (for recording and diagnostics)."""

    command: WheelCommand
    share: SharedState
    law: LawOutput | None  # None while waiting for data or stopped
    e: np.ndarray
    ages_s: dict[int, float] = field(default_factory=dict)  # age of each input used, s
    u: np.ndarray = field(default_factory=lambda: np.zeros(2))  # head acceleration commanded, m/s^2


class _Receiver:
    """Sensor samples and shares as a participant sees them, after the network's faults."""

    def __init__(self, scenario: Scenario, robot: int):
        self.robot = robot
        self.physics_hz = scenario.rates.physics_hz
        self.injector = FaultInjector(scenario.network, scenario.seed)
        self.sample: SensorSample | None = None
        self.inputs: dict[int, SharedState] = {}
        self.out_of_order = 0  # delivered after a newer one from the same sender (kept the newer)
        self.events: list[dict[str, Any]] = []

    def receive_sensor(self, sample: SensorSample) -> None:
        self.injector.receive("sensor", self.robot, self.robot, sample.t_s, sample, SIZE_BYTES["sensor"])

    def receive_share(self, share: SharedState) -> None:
        # sent when it was made (``step``); its content may be older (``t_s``, the sample's instant)
        sent = share.step / self.physics_hz
        self.injector.receive("share", share.robot, self.robot, sent, share, SIZE_BYTES["share"])

    def _deliver(self, now_s: float) -> None:
        for channel, sender, msg in self.injector.due(now_s):
            if channel == "sensor":
                if self.sample is None or msg.step > self.sample.step:
                    self.sample = msg
                else:
                    self.out_of_order += 1
            elif msg.hops != NO_STATE:
                held = self.inputs.get(sender)
                if held is None or msg.step > held.step:
                    self.inputs[sender] = msg
                else:
                    self.out_of_order += 1


class FollowerCore(_Receiver):
    """The controller of follower ``robot``, using only what that robot may know."""

    def __init__(self, scenario: Scenario, robot: int, controller: str | None = None):
        super().__init__(scenario, robot)
        self.scenario = scenario
        spec = scenario.follower(robot)
        g = scenario.graph
        self.hears = spec.hears
        self.leader = scenario.leader.id
        self.neighbour_offsets = {j: np.array(scenario.follower(j).offset_m) for j in g.neighbours(robot)}
        self.offset = np.array(spec.offset_m)
        self.params = spec.params
        self.settings = scenario.agent
        name = controller or scenario.controller
        self.h = 1.0 / scenario.rates.control_hz
        self.law = make_law(name, scenario.gains[name], g.kappa(robot), self.h)
        self.started = False  # first step with a path to the leader done
        self.graph_hops = g.hops_from_leader()[robot]
        self.max_hops = len(scenario.robot_ids)
        self.control_steps = scenario.rates.steps(scenario.rates.control_hz)
        self.share_every = scenario.rates.control_hz // scenario.rates.share_hz
        self.announced = False  # the one optimistic share before the first data (see _brake)
        self.stopped = False
        self.waiting_steps = 0  # steps before the first path to the leader
        self.stopped_steps = 0
        self.safe_stops = 0
        self.saturated_steps = 0  # steps where max_accel_mps2 capped the law's u
        self.stale_used = {j: 0 for j in self.hears}
        self.unused = {j: 0 for j in self.hears}  # too old (or stale under "absent")

    def _usable(self, now_s: float) -> dict[int, tuple[SharedState, float]]:
        """Inputs this step may use, each with its age (s), after the staleness rules."""
        s = self.settings
        out = {}
        for j in self.hears:
            share = self.inputs.get(j)
            if share is None:
                continue
            age = now_s - share.t_s
            # compare in whole physics steps: a float age of exactly max_age_ms would be dropped or kept
            # depending on the absolute time (2490/1000 - 1990/1000 > 0.5)
            age_ms = round(age * self.physics_hz) * 1000.0 / self.physics_hz
            if age_ms > s.max_age_ms:
                self.unused[j] += 1
                continue
            if age_ms > s.stale_after_ms:
                if s.stale_policy == "absent":
                    self.unused[j] += 1
                    continue
                self.stale_used[j] += 1
            out[j] = (share, age)
        return out

    def _view(self, share: SharedState, age: float) -> tuple[np.ndarray, np.ndarray]:
        """(z_j, v_j) as used now: as received, or extrapolated over its age."""
        if self.settings.stale_policy == "extrapolate" and age > 0:
            return share.z + age * share.vel + (0.5 * age * age) * share.u, share.vel + age * share.u
        return share.z, share.vel

    def step(self, step: int) -> FollowerStep:
        """One control step at physics step ``step``, from what has been delivered by then."""
        now = step / self.physics_hz
        self._deliver(now)
        sample = self.sample
        if sample is None:  # not one sensor sample yet: nothing is known, command nothing
            self.waiting_steps += 1
            command = WheelCommand(self.robot, step, now, np.zeros(2))
            share = SharedState(self.robot, step, now, _ZERO2, _ZERO2, _ZERO2, _ZERO2, NO_STATE)
            return FollowerStep(command, share, None, np.zeros(2))
        state = sample.state
        z = state[:2].copy()
        v = head_velocity(state, self.params.head_offset_m)
        usable = self._usable(now)
        hops = [share.hops for share, _ in usable.values() if share.hops >= 0]
        if not hops:
            return self._brake(step, now, sample, z, v, usable)
        if self.stopped:
            self.stopped = False
            _event(self.events, now, self.robot, "resume", f"robot {self.robot}: path to the leader back, resuming")
        self.started = True
        nbrs = []
        lead = None
        coupling = np.zeros(2)
        abs_s = np.zeros(2)
        for j, (share, age) in usable.items():
            zj, vj = self._view(share, age)
            coupling += share.u
            if j == self.leader:
                lead = (zj, vj)
            else:
                nbrs.append((zj, vj, self.neighbour_offsets[j]))
                abs_s += np.abs(share.S)
        e, edot = local_formation_error(z, v, self.offset, nbrs, lead)
        self.law.kappa = float(len(usable))  # kappa_i = d_i + b_i over the inputs actually used
        out = self.law.step(e, edot, coupling, abs_s)
        cap = self.settings.max_accel_mps2
        if cap < math.inf:
            norm = math.hypot(out.u[0], out.u[1])
            if norm > cap:  # the effort budget: scale, keeping the direction
                shared_is_u = out.u_shared is out.u
                out.u = out.u * (cap / norm)
                if shared_is_u:  # neighbours couple to what this robot really does
                    out.u_shared = out.u
                self.saturated_steps += 1
        tau = torques_for_acceleration(state, out.u, self.params)
        command = WheelCommand(self.robot, step, now, tau)
        # Hop counts can only grow along a cycle cut off from the leader ("count to infinity"); past
        # the number of robots no simple path exists, so the cycle learns it has no path.
        my_hops = 1 + min(hops)
        share = SharedState(
            self.robot, step, sample.t_s, z, v, out.u_shared, out.S, my_hops if my_hops <= self.max_hops else NO_PATH
        )
        ages = {j: age for j, (_, age) in usable.items()}
        return FollowerStep(command, share, out, e, ages, out.u)

    def _brake(self, step, now, sample, z, v, usable) -> FollowerStep:
        """No usable path to the leader: bring the robot to a controlled stop (u = -k v, |u| capped)."""
        s = self.settings
        if self.started and not self.stopped:
            self.stopped = True
            self.safe_stops += 1
            _event(
                self.events,
                now,
                self.robot,
                "safe_stop",
                f"robot {self.robot}: no usable path to the leader; controlled stop",
            )
        if self.started:
            self.stopped_steps += 1
        else:
            self.waiting_steps += 1
        u = -s.stop_gain_per_s * v
        norm = math.hypot(u[0], u[1])
        if norm > s.stop_decel_mps2:
            u = u * (s.stop_decel_mps2 / norm)
        tau = torques_for_acceleration(sample.state, u, self.params)
        command = WheelCommand(self.robot, step, now, tau)
        # In its very first share a follower announces its distance in the graph, so the team starts
        # together instead of one hop at a time; after that, no path means NO_PATH (a silent leader is
        # noticed downstream within two control periods).
        hops = self.graph_hops if not (self.started or self.announced) else NO_PATH
        if (step // self.control_steps) % self.share_every == 0:  # only a share that is sent counts
            self.announced = True
        share = SharedState(self.robot, step, sample.t_s, z, v, u, _ZERO2, hops)
        ages = {j: age for j, (_, age) in usable.items()}
        return FollowerStep(command, share, None, np.zeros(2), ages, u)

    def diagnostics(self) -> dict[str, Any]:
        return {
            "waiting_steps": self.waiting_steps,
            "stopped_steps": self.stopped_steps,
            "safe_stops": self.safe_stops,
            "saturated_steps": self.saturated_steps,
            "stale_used": {str(j): n for j, n in self.stale_used.items()},
            "unused_inputs": {str(j): n for j, n in self.unused.items()},
            "out_of_order": self.out_of_order,
            "links": self.injector.counters(),
            "events": self.events[-200:],
        }


class LeaderCore(_Receiver):
    """Drives the leader robot along its reference; shares its state and commanded acceleration u_n."""

    def __init__(self, scenario: Scenario):
        super().__init__(scenario, scenario.leader.id)
        self.spec = scenario.leader
        self.start = np.array(self.spec.initial_pose[:2])

    def step(self, step: int) -> tuple[WheelCommand, SharedState, np.ndarray]:
        now = step / self.physics_hz
        self._deliver(now)
        if self.sample is None:
            return (
                WheelCommand(self.robot, step, now, np.zeros(2)),
                SharedState(self.robot, step, now, _ZERO2, _ZERO2, _ZERO2, _ZERO2, NO_STATE),
                np.zeros(2),
            )
        state = self.sample.state
        z = state[:2].copy()
        v = head_velocity(state, self.spec.params.head_offset_m)
        # The reference is a function of time: the leader evaluates it at the sample's instant.
        u = leader_acceleration(self.sample.t_s, z, v, self.start, self.spec.reference, self.spec.tracking)
        tau = torques_for_acceleration(state, u, self.spec.params)
        share = SharedState(self.robot, step, self.sample.t_s, z, v, u, _ZERO2, 0)
        return WheelCommand(self.robot, step, now, tau), share, u

    def diagnostics(self) -> dict[str, Any]:
        return {"out_of_order": self.out_of_order, "links": self.injector.counters()}
