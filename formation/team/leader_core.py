"""The leader's on-board computer: drives the leader robot along its reference and shares its
state and commanded acceleration u_n."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..messages import SharedState
from ..reference import leader_acceleration
from ..robot import head_velocity_scalar
from ..scenario import Scenario
from .actuation import actuate, rest_command
from .control_step import ControlStep, idle_step
from .receiver import Receiver

_ZERO2 = np.zeros(2)


class LeaderCore(Receiver):
    """Drives the leader robot along its reference; shares its state and commanded acceleration u_n."""

    def __init__(self, scenario: Scenario):
        super().__init__(scenario, scenario.leader.id)
        self.spec = scenario.leader
        self.hears: tuple[int, ...] = ()  # the leader follows its reference, not the team
        self.start = np.array(self.spec.initial_pose[:2])
        self.command_mode = scenario.command(self.robot)  # "torque" | "velocity"
        self.h = 1.0 / scenario.rates.control_hz
        self.limited_steps: dict[str, int] = {}  # steps where a limit of the robot cut u, per limit

    def step(self, step: int, deliver_until_s: float | None = None) -> ControlStep:
        """One control step at physics step ``step``: follow the reference from the latest sample.

        ``deliver_until_s``: see :meth:`~formation.team.receiver.Receiver.deliver_for_step`.
        """
        now = self.deliver_for_step(step, deliver_until_s)
        if self.sample is None:
            idle = idle_step(self.robot, step, now)
            idle.command = rest_command(self.robot, step, now, self.command_mode)
            return idle
        state = self.sample.state
        x, y, theta, speed, yaw_rate = state.tolist()  # floats: numpy costs ~1 us per call on 2 numbers
        z = np.array((x, y))
        v = np.array(head_velocity_scalar(theta, speed, yaw_rate, self.spec.params.head_offset_m))
        # The reference is a function of time: the leader evaluates it at the sample's instant.
        u = leader_acceleration(self.sample.t_s, z, v, self.start, self.spec.reference, self.spec.tracking)
        act = actuate(self.robot, step, now, state, u, self.spec.params, self.command_mode, self.h)
        for name in act.limited:
            self.limited_steps[name] = self.limited_steps.get(name, 0) + 1
        # the followers couple to what the leader really does (u itself when nothing cut it)
        share = SharedState(self.robot, step, self.sample.t_s, z, v, act.u_applied, _ZERO2, 0)
        return ControlStep(act.command, share, u)

    def diagnostics(self) -> dict[str, Any]:
        return {
            "out_of_order": self.out_of_order,
            "links": self.injector.counters(),
            "command": self.command_mode,
            "limited_steps": dict(self.limited_steps),
        }
