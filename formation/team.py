"""The three kinds of participant of a run, as plain objects that exchange messages.

- :class:`PlantCore`: the robots' hardware (dynamics, disturbances, torque limits). Knows nothing of
  graphs or controllers.
- :class:`FollowerCore`: one follower's on-board computer: its own sensor sample and the shared
  states of the robots it hears from in, wheel torques and its own shared state out.
- :class:`LeaderCore`: drives the leader robot along its reference and shares its state and u_n.

The in-process simulation wires these together directly; the networked processes wire the very
same objects through Zenoh. Identical inputs give bit-identical outputs, which is what makes a
lockstep run over the network equal to the in-process simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .controllers import LawOutput, make_law
from .formation_error import local_formation_error
from .messages import SensorSample, SharedState, WheelCommand
from .reference import leader_acceleration
from .robot import ParamArrays, head_velocity, rk4_step, torques_for_acceleration
from .scenario import Scenario

VELOCITY_LOOP_GAIN = 50.0  # rad/s: bandwidth of the emulated motor controller for velocity commands
_DISTURBANCE_BLOCK = 1024  # physics steps of disturbance drawn at once (per robot)
_ZERO2 = np.zeros(2)


class PlantCore:
    """Fixed-step physics for some or all robots of a scenario.

    Each robot's disturbance comes from its own generator seeded with (scenario seed, robot id), so
    a plant emulating a subset of the robots produces the same trajectories for them.
    """

    def __init__(self, scenario: Scenario, robots: tuple[int, ...] | None = None):
        self.scenario = scenario
        self.robots = tuple(robots) if robots is not None else scenario.robot_ids
        for r in self.robots:
            if r not in scenario.robot_ids:
                raise ValueError(f"robot {r} is not in scenario {scenario.name!r} (robots: {scenario.robot_ids})")
        params = [scenario.params(r) for r in self.robots]
        self.params = ParamArrays.stack(params)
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

    def _refill(self) -> None:
        block = np.empty((_DISTURBANCE_BLOCK, len(self.robots), 3))
        for k, (rng, b) in enumerate(zip(self._rngs, self._bounds)):
            block[:, k, :] = rng.uniform(-b, b, size=(_DISTURBANCE_BLOCK, 3))
        self._block, self._block_pos = block, 0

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

    def advance(self, n_steps: int) -> None:
        """Integrate ``n_steps`` physics steps with the held torques."""
        for _ in range(n_steps):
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
        return self.step * self.h

    def sample(self, robot: int) -> SensorSample:
        """The robot's state now, as its sensors report it (exact: no sensor noise is modelled)."""
        return SensorSample(robot, self.step, self.t_s, self.states[self._row[robot]].copy())


@dataclass
class FollowerStep:
    """Everything one control step of a follower produced (for recording and diagnostics)."""

    command: WheelCommand
    share: SharedState
    law: LawOutput | None  # None while the follower still waits for its first inputs
    e: np.ndarray
    ages_s: dict[int, float] = field(default_factory=dict)  # age of each input used, s


class FollowerCore:
    """The controller of follower ``robot``, using only what that robot may know."""

    def __init__(self, scenario: Scenario, robot: int, controller: str | None = None):
        self.scenario = scenario
        self.robot = robot
        spec = scenario.follower(robot)
        g = scenario.graph
        self.hears = spec.hears
        self.leader = scenario.leader.id
        self.pinned = g.pinned(robot)
        self.neighbours = g.neighbours(robot)
        self.offset = np.array(spec.offset_m)
        self.neighbour_offsets = {j: np.array(scenario.follower(j).offset_m) for j in self.neighbours}
        self.params = spec.params
        name = controller or scenario.controller
        self.h = 1.0 / scenario.rates.control_hz
        self.law = make_law(name, scenario.gains[name], g.kappa(robot), self.h)
        self.waiting_steps = 0  # control steps spent without a message from every robot heard

    def step(self, sample: SensorSample, inputs: dict[int, SharedState]) -> FollowerStep:
        """One control step from the own sensor sample and the latest shared state of each robot heard."""
        state = sample.state
        z = state[:2].copy()
        v = head_velocity(state, self.params.head_offset_m)
        if any(j not in inputs for j in self.hears):
            # No formation error is defined without every neighbour: hold still and wait.
            self.waiting_steps += 1
            command = WheelCommand(self.robot, sample.step, sample.t_s, np.zeros(2))
            share = SharedState(self.robot, sample.step, sample.t_s, z, v, _ZERO2.copy(), _ZERO2.copy())
            return FollowerStep(command, share, None, np.zeros(2))
        nbrs = [(inputs[j].z, inputs[j].vel, self.neighbour_offsets[j]) for j in self.neighbours]
        lead = (inputs[self.leader].z, inputs[self.leader].vel) if self.pinned else None
        e, edot = local_formation_error(z, v, self.offset, nbrs, lead)
        coupling = np.zeros(2)
        abs_s = np.zeros(2)
        for j in self.hears:
            coupling += inputs[j].u
            if j != self.leader:
                abs_s += np.abs(inputs[j].S)
        out = self.law.step(e, edot, coupling, abs_s)
        tau = torques_for_acceleration(state, out.u, self.params)
        command = WheelCommand(self.robot, sample.step, sample.t_s, tau)
        share = SharedState(self.robot, sample.step, sample.t_s, z, v, out.u_shared, out.S)
        ages = {j: sample.t_s - inputs[j].t_s for j in self.hears}
        return FollowerStep(command, share, out, e, ages)


class LeaderCore:
    """Drives the leader robot along its reference; shares its state and commanded acceleration u_n."""

    def __init__(self, scenario: Scenario):
        self.spec = scenario.leader
        self.robot = self.spec.id
        self.start = np.array(self.spec.initial_pose[:2])

    def step(self, sample: SensorSample) -> tuple[WheelCommand, SharedState, np.ndarray]:
        state = sample.state
        z = state[:2].copy()
        v = head_velocity(state, self.spec.params.head_offset_m)
        u = leader_acceleration(sample.t_s, z, v, self.start, self.spec.reference, self.spec.tracking)
        tau = torques_for_acceleration(state, u, self.spec.params)
        command = WheelCommand(self.robot, sample.step, sample.t_s, tau)
        share = SharedState(self.robot, sample.step, sample.t_s, z, v, u, _ZERO2.copy())
        return command, share, u
