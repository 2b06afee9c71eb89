"""The robots' hardware: dynamics, disturbances, torque limits, the command watchdog and braking.

Knows nothing of graphs or controllers. Commands arrive through :meth:`PlantCore.receive_command`
(the actuation channel's faults apply there) and are held (zero-order hold) while the physics
integrates at ``physics_hz``.

Braking is what a real base driver does when it stops trusting its commands: it brings the robot
to rest and holds it there. A torque-commanded robot gets, at every physics step, the nominal
model's torques (eq. 12) for the head acceleration ``u = -BRAKE_GAIN_PER_S * v_head`` with
``|u|`` capped at the scenario's ``plant.brake_decel_mps2``, saturated at the torque limit; at rest
the same law holds it against the disturbance. A velocity-commanded robot gets the set-point zero.
The watchdog brakes one robot until its next command; :meth:`PlantCore.halt` (a stop, the end of
the run, the loss of the launcher) brakes every robot for the rest of the run and ignores commands.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import compiled_physics
from ..faults import FaultInjector
from ..messages import SensorSample, WheelCommand
from ..robot import ParamArrays, head_velocity, rk4_block, rk4_step, scalar_params, torques_for_acceleration
from ..scalar import clip
from ..scenario import Scenario
from ..velocity_command import clip_setpoint, lag_increment, rim_limited
from .common import EVENTS_KEPT, SIZE_BYTES, add_event
from .divergence import check_state

_DISTURBANCE_BLOCK = 1024  # physics steps of disturbance drawn at once (per robot)
# Up to this many robots the physics runs on Python floats, robot by robot (rk4_step_scalar, ~2 us
# per robot); beyond, on arrays (rk4_step, ~50 us whatever the number). Both give the same bits.
SCALAR_PHYSICS_MAX_ROBOTS = 24
BRAKE_GAIN_PER_S = 50.0  # braking: u = -gain * v_head (capped at brake_decel_mps2), at the physics rate
AT_REST_MPS = 0.01  # head speed below which a braking robot counts as at rest (for the reports)


class PlantCore:
    """Fixed-step physics for some or all robots of a scenario.

    Each robot's disturbance comes from its own generator seeded with (scenario seed, robot id), so
    a plant emulating a subset of the robots produces the same trajectories for them. Commands go
    through :meth:`receive_command` (faults of the actuation channel apply there) and are held
    (zero-order hold); a robot whose last command is older than ``command_timeout_ms`` of simulated
    time is braked to rest until the next one (the watchdog, the last line of defence).
    """

    def __init__(self, scenario: Scenario, robots: tuple[int, ...] | None = None):
        self.scenario = scenario
        self.robots = tuple(robots) if robots is not None else scenario.robot_ids
        for r in self.robots:
            if r not in scenario.robot_ids:
                raise ValueError(f"robot {r} is not in scenario {scenario.name!r} (robots: {scenario.robot_ids})")
        params = [scenario.params(r) for r in self.robots]
        self._robot_params = params
        self.params = ParamArrays.stack(params)
        self.physics_hz = scenario.rates.physics_hz
        self.h = 1.0 / scenario.rates.physics_hz
        self.states = np.array([[*scenario.initial_pose(r), 0.0, 0.0] for r in self.robots], dtype=float)
        self.tau = np.zeros((len(self.robots), 2))
        self._bounds = np.array([p.disturbance_bound for p in params])
        self._rngs = [np.random.default_rng([scenario.seed, r]) for r in self.robots]
        self._block = np.zeros((0, len(self.robots), 3))
        # per robot, the same block (robots, steps, 3): lists of floats for the scalar physics, an array compiled
        self._block_rows: list | np.ndarray = []
        self._block_pos = 0
        self._scalar_params = [scalar_params(p) for p in params]
        self._scalar_physics = len(self.robots) <= SCALAR_PHYSICS_MAX_ROBOTS
        # the compiled physics (same bits as the scalar one, any number of robots), where switched on
        self._compiled = compiled_physics.kernel() if compiled_physics.enabled() else None
        if self._compiled is not None:
            self._scalar_physics = True
            self._kernel_params = np.array(self._scalar_params, dtype=float).reshape(len(self.robots), 5)
        self.step = 0
        self._row = {r: k for k, r in enumerate(self.robots)}
        self._velocity_targets: dict[int, tuple[float, float]] = {}  # row -> (v_mps, omega_radps)
        self._velocity_refs: dict[int, tuple[float, float]] = {}  # row -> the speed loop's reference
        self.injector = FaultInjector(scenario.network, scenario.seed)
        self.watchdog_steps = max(1, int(round(scenario.plant.command_timeout_ms / 1000.0 * scenario.rates.physics_hz)))
        # per robot row, as Python lists: read and written once per command (numpy scalars cost more)
        self.last_command_step = [0] * len(self.robots)
        self.last_applied = [-1] * len(self.robots)  # step of the sample answered
        self.zeroed = [False] * len(self.robots)  # braking because of the watchdog
        self._torque_limits = [float(x) for x in self.params.max_torque_Nm]  # N m (inf: none)
        self.brake_decel_mps2 = scenario.plant.brake_decel_mps2
        self.halted: str | None = None  # why every robot is braked for good (None: running)
        self.halted_at_s: float | None = None
        self.at_rest_s: float | None = None  # when every robot was at rest after the halt
        self.commands_after_halt = 0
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
        if self._compiled is not None:
            self._block_rows = np.ascontiguousarray(block.transpose(1, 0, 2))
        elif self._scalar_physics:
            self._block_rows = block.transpose(1, 0, 2).tolist()

    # ------------------------------------------------------------ commands
    def receive_command(self, cmd: WheelCommand) -> None:
        """A command arrived from robot ``cmd.robot``'s controller (it takes effect when delivered)."""
        if cmd.robot not in self._row:
            raise ValueError(f"robot {cmd.robot} is not emulated here")
        if self.injector.null:
            self._apply(cmd)
            return
        # now_s: the injector refuses stamps far ahead of its clock; without it, a controller silent
        # for longer than that tolerance would have its first command refused against a stale clock
        self.injector.receive("actuation", cmd.robot, cmd.robot, cmd.t_s, cmd, SIZE_BYTES["actuation"], now_s=self.t_s)
        self._deliver()

    def _deliver(self) -> None:
        for _, _, cmd in self.injector.due(self.t_s):
            self._apply(cmd)

    def _apply(self, cmd: WheelCommand) -> None:
        k = self._row[cmd.robot]
        if self.halted is not None:  # stopped for good: nothing starts the robots again in this run
            self.commands_after_halt += 1
            return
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
            add_event(self.events, self.t_s, cmd.robot, "watchdog_clear", f"robot {cmd.robot}: commands resumed")
        if self.on_apply is not None:
            self.on_apply(cmd.robot, cmd)

    def set_torques(self, robot: int, tau: np.ndarray) -> np.ndarray:
        """Hold ``tau`` (N m) on ``robot`` from now on, saturated at its limit; returns what is applied."""
        k = self._row[robot]
        self._velocity_targets.pop(k, None)
        limit = self._torque_limits[k]
        # Python floats: numpy costs ~1 us per call on 2 numbers
        tau_r, tau_l = (float(t) for t in (tau.tolist() if isinstance(tau, np.ndarray) else tau))
        if limit < math.inf:
            tau_r, tau_l = clip(tau_r, -limit, limit), clip(tau_l, -limit, limit)
        applied = np.array((tau_r, tau_l))
        self.tau[k] = applied
        return applied

    def set_velocity(self, robot: int, v_mps: float, omega_radps: float) -> None:
        """Track body velocities from now on, as a real base's own speed loop would.

        The set-points are clipped to the robot's speed and rim-speed limits
        (:func:`~formation.velocity_command.clip_setpoint`); a reference follows them through the
        first-order lag ``speed_loop_time_constant_s`` with the acceleration limits
        (:func:`~formation.velocity_command.lag_increment`, the model the agents invert), and the
        motor servo makes the measured velocities reach that reference at every physics step
        (deadbeat, through Mbar and Bbar of eq. 8, torques saturated at ``max_torque_Nm``). The
        disturbance therefore moves the velocities for one physics step only, on the yaw rate as on
        the forward speed: a geared servo is stiff, and the paper's disturbance on a 32 g robot
        (210 rad/s^2 of yaw) would otherwise swamp any set-point.
        """
        k = self._row[robot]
        if k not in self._velocity_targets:  # from torque mode or rest: the reference starts at the state
            self._velocity_refs[k] = (float(self.states[k, 3]), float(self.states[k, 4]))
        self._velocity_targets[k] = clip_setpoint(float(v_mps), float(omega_radps), self._robot_params[k])

    def _velocity_torques(self) -> None:
        p, h = self.params, self.h
        for k, (v_sp, w_sp) in self._velocity_targets.items():
            rp = self._robot_params[k]
            v, w = float(self.states[k, 3]), float(self.states[k, 4])
            if not (math.isfinite(v) and math.isfinite(w)):
                continue
            v_old, w_old = self._velocity_refs[k]
            tau_s = rp.speed_loop_time_constant_s
            v_ref = v_old + lag_increment(v_sp - v_old, tau_s, rp.max_linear_accel_mps2, h)
            w_ref = w_old + lag_increment(w_sp - w_old, tau_s, rp.max_yaw_accel_radps2, h)
            v_ref, w_ref = rim_limited(v_old, w_old, v_ref, w_ref, rp, h)  # each wheel's limit, on the way too
            r, big_r, m, yaw = p.wheel_radius_m[k], p.half_width_m[k], p.mass_kg[k], p.yaw_inertia[k]
            total = r * m * (v_ref - v) / h
            diff = r * yaw * (w_ref - w) / (h * big_r)
            wanted = np.array([0.5 * (total + diff), 0.5 * (total - diff)])
            limit = p.max_torque_Nm[k]
            applied = np.minimum(np.maximum(wanted, -limit), limit)
            if (applied != wanted).any():  # the servo saturates: its reference waits for the robot
                v_ref = v + h * (applied[0] + applied[1]) / (r * m)
                w_ref = w + h * big_r * (applied[0] - applied[1]) / (r * yaw)
            self._velocity_refs[k] = (v_ref, w_ref)
            self.tau[k] = applied

    def _brake(self, k: int) -> None:
        """Robot row ``k`` brakes from now on: velocity set-point zero, or the braking torques."""
        r = self.robots[k]
        if k in self._velocity_targets:
            self.set_velocity(r, 0.0, 0.0)  # a velocity-commanded robot: its motor loop brakes
        else:
            self.set_torques(r, np.zeros(2))  # replaced at every step by _braking_torques
        self.zeroed[k] = True

    def _braking_torques(self) -> None:
        """Torques of every braking, torque-commanded robot for this step (see the module docstring)."""
        for k, braking in enumerate(self.zeroed):
            if not braking or k in self._velocity_targets:
                continue
            p = self._robot_params[k]
            state = self.states[k]
            if not np.isfinite(state).all():
                continue
            u = -BRAKE_GAIN_PER_S * head_velocity(state, p.head_offset_m)
            norm = math.hypot(u[0], u[1])
            if norm > self.brake_decel_mps2:
                u = u * (self.brake_decel_mps2 / norm)
            tau = torques_for_acceleration(state, u, p)
            limit = self.params.max_torque_Nm[k]
            self.tau[k] = np.minimum(np.maximum(tau, -limit), limit)

    def halt(self, reason: str) -> None:
        """Brake every robot to rest and hold it there for the rest of the run (idempotent).

        For a stop request, the end of the run and the loss of the launcher: commands that arrive
        afterwards are counted (``commands_after_halt``) and ignored.
        """
        if self.halted is not None:
            return
        self.halted = reason
        self.halted_at_s = self.t_s
        for k in range(len(self.robots)):
            self._brake(k)
        add_event(self.events, self.t_s, -1, "halt", f"every robot brakes to rest: {reason}")

    def at_rest(self) -> bool:
        """Every robot's head speed is below AT_REST_MPS."""
        speeds = [math.hypot(*head_velocity(self.states[k], p.head_offset_m)) for k, p in enumerate(self._robot_params)]
        return all(s < AT_REST_MPS for s in speeds)

    def _watchdog(self) -> None:
        step, limit = self.step, self.watchdog_steps
        late = [k for k, last in enumerate(self.last_command_step) if step - last > limit and not self.zeroed[k]]
        if late:
            for k in late:
                r = self.robots[k]
                self._brake(k)
                self.watchdog_trips[r] += 1
                last_t = self.last_command_step[k] / self.physics_hz
                age_ms = (self.t_s - last_t) * 1000.0
                add_event(
                    self.events,
                    self.t_s,
                    r,
                    "watchdog",
                    f"watchdog: robot {r} had no command for {age_ms:.0f} ms; braking to rest",
                )
                self.events[-1]["last_command_t_s"] = last_t

    # ------------------------------------------------------------ physics
    def advance(self, n_steps: int) -> None:
        """Integrate ``n_steps`` physics steps with the held commands."""
        done = 0
        while done < n_steps:
            if self._scalar_physics and self._quiet():
                done += self._advance_quiet(n_steps - done)
                continue
            self._advance_one()
            done += 1

    def _quiet(self) -> bool:
        """Nothing but the physics can happen at this step: no delivery due, no velocity servo, no
        braking, no halt (so the held torques stay as they are)."""
        return not (self.injector.pending or self._velocity_targets or self.halted is not None or any(self.zeroed))

    def _advance_quiet(self, n_steps: int) -> int:
        """Up to ``n_steps`` steps of physics alone, on Python floats, while :meth:`_quiet` holds and no
        robot can be late for the watchdog; returns how many were done (at least one)."""
        # the watchdog runs when step - oldest command step > watchdog_steps: stop before that step
        n = min(n_steps, self._oldest_command_step() + self.watchdog_steps - self.step + 1)
        if n < 1:
            self._advance_one()
            return 1
        if self._block_pos == self._block.shape[0]:
            self._refill()
        n = min(n, self._block.shape[0] - self._block_pos)
        self._scalar_steps(n)
        self._block_pos += n
        self.step += n
        return n

    def _scalar_steps(self, n: int) -> None:
        """``n`` physics steps of every robot from the block's current row, torques held (scalar or compiled)."""
        pos, h = self._block_pos, self.h
        if self._compiled is not None:
            states = np.array(self.states, dtype=float)  # a new array: a caller may hold the old one
            self._compiled(states, self.tau, self._block_rows, pos, n, self._kernel_params, h)
            self.states = states
            return
        rows = self.states.tolist()
        rk4_block(rows, self.tau.tolist(), self._block_rows, pos, n, self._scalar_params, h)
        self.states = np.array(rows)

    def _advance_one(self) -> None:
        """One physics step with everything that may happen at it (deliveries, watchdog, servo, braking)."""
        if self.injector.pending:
            self._deliver()
        # no robot can be late while the oldest last command is recent: skip the array work then
        if self.step - self._oldest_command_step() > self.watchdog_steps:
            self._watchdog()
        if self._velocity_targets:
            self._velocity_torques()
        if any(self.zeroed):
            self._braking_torques()
        if self._block_pos == self._block.shape[0]:
            self._refill()
        if self._scalar_physics:
            self._scalar_steps(1)
        else:
            self.states = rk4_step(self.states, self.tau, self._block[self._block_pos], self.params, self.h)
        self._block_pos += 1
        self.step += 1
        if self.halted is not None and self.at_rest_s is None and self.step % 10 == 0 and self.at_rest():
            self.at_rest_s = self.t_s

    def _oldest_command_step(self) -> int:
        return min(self.last_command_step) if self.robots else self.step

    @property
    def t_s(self) -> float:
        # step / rate, never step * h: every participant computes instants this way, so the fault
        # model compares equal times exactly (350 * 0.001 != 350 / 1000 in floating point).
        return self.step / self.physics_hz

    def diverged(self) -> list[int]:
        """Robots whose state is no longer finite, or beyond the wire's physical ranges (a law gone
        unstable): their samples could not be sent, a run cannot go on with them."""
        return [r for r, row in zip(self.robots, self.states.tolist()) if not check_state(row)]

    def sample(self, robot: int) -> SensorSample:
        """The robot's state now, as its sensors report it (exact: no sensor noise is modelled)."""
        return SensorSample(robot, self.step, self.t_s, self.states[self._row[robot]].copy())

    def diagnostics(self) -> dict[str, Any]:
        return {
            "commands_applied": {str(r): n for r, n in self.commands_applied.items()},
            "commands_stale": {str(r): n for r, n in self.commands_stale.items()},
            "watchdog_trips": {str(r): n for r, n in self.watchdog_trips.items()},
            "halted": self.halted,
            "halted_at_s": self.halted_at_s,
            "at_rest_s": self.at_rest_s,
            "commands_after_halt": self.commands_after_halt,
            "links": self.injector.counters(),
            "events": self.events[-EVENTS_KEPT:],
        }
