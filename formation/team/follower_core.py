"""One follower's on-board computer: its own sensor samples and the shared states of the robots it
hears from in; wheel torques and its own shared state out (one :class:`ControlStep` per tick)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..controllers import make_law
from ..formation_error import local_formation_error
from ..messages import NO_PATH, SensorSample, SharedState
from ..robot import head_velocity_scalar
from ..scenario import Scenario
from ..schedule import Schedule
from .actuation import actuate, rest_command
from .common import EVENTS_KEPT, add_event
from .control_step import ControlStep, idle_step
from .receiver import Receiver

_ZERO2 = np.zeros(2)


class FollowerCore(Receiver):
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
        self.schedule = Schedule.of(scenario)  # which ticks make a share
        self.announced = False  # the one optimistic share before the first data (see _brake)
        self.stopped = False
        self.waiting_steps = 0  # steps before the first path to the leader
        self.stopped_steps = 0
        self.safe_stops = 0
        self.saturated_steps = 0  # steps where max_accel_mps2 capped the law's u
        self.command_mode = scenario.command(robot)  # "torque" | "velocity"
        self.limited_steps: dict[str, int] = {}  # steps where a limit of the robot cut u, per limit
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

    def step(self, step: int, deliver_until_s: float | None = None) -> ControlStep:
        """One control step at physics step ``step``, from what has been delivered by then.

        ``deliver_until_s``: see :meth:`~formation.team.receiver.Receiver.deliver_for_step`.
        """
        now = self.deliver_for_step(step, deliver_until_s)
        sample = self.sample
        if sample is None:  # not one sensor sample yet: nothing is known, command nothing
            self.waiting_steps += 1
            idle = idle_step(self.robot, step, now)
            idle.command = rest_command(self.robot, step, now, self.command_mode)
            return idle
        state = sample.state
        x, y, theta, speed, yaw_rate = state.tolist()  # floats: numpy costs ~1 us per call on 2 numbers
        z = np.array((x, y))
        v = np.array(head_velocity_scalar(theta, speed, yaw_rate, self.params.head_offset_m))
        usable = self._usable(now)
        hops = [share.hops for share, _ in usable.values() if share.hops >= 0]
        if not hops:
            return self._brake(step, now, sample, z, v, usable)
        if self.stopped:
            self.stopped = False
            add_event(self.events, now, self.robot, "resume", f"robot {self.robot}: path to the leader back, resuming")
        self.started = True
        nbrs = []
        lead = None
        # sums per axis on Python floats (the same additions in the same order as on 2-vectors)
        cx = cy = sx = sy = 0.0
        extrapolate = self.settings.stale_policy == "extrapolate"
        for j, (share, age) in usable.items():
            zj, vj = self._view(share, age) if extrapolate else (share.z, share.vel)
            ux, uy = share.u.tolist()
            cx += ux
            cy += uy
            if j == self.leader:
                lead = (zj, vj)
            else:
                nbrs.append((zj, vj, self.neighbour_offsets[j]))
                s_x, s_y = share.S.tolist()
                sx += abs(s_x)
                sy += abs(s_y)
        coupling = np.array((cx, cy))
        abs_s = np.array((sx, sy))
        e, edot = local_formation_error(z, v, self.offset, nbrs, lead)
        self.law.kappa = float(len(usable))  # kappa_i = d_i + b_i over the inputs actually used
        out = self.law.step(e, edot, coupling, abs_s)
        shared_is_u = out.u_shared is out.u
        law_u = out.u
        cap = self.settings.max_accel_mps2
        if cap < math.inf:
            norm = math.hypot(out.u[0], out.u[1])
            if norm > cap:  # the effort budget: scale, keeping the direction
                out.u = out.u * (cap / norm)
                self.saturated_steps += 1
        act = actuate(self.robot, step, now, state, out.u, self.params, self.command_mode, self.h)
        for name in act.limited:
            self.limited_steps[name] = self.limited_steps.get(name, 0) + 1
        if act.u_applied is not law_u:  # cut by the budget or the robot's limits: no wind-up
            self.law.actuator_limited(act.u_applied)
        if shared_is_u:  # neighbours couple to what this robot really does
            out.u_shared = act.u_applied
        command = act.command
        # Hop counts can only grow along a cycle cut off from the leader ("count to infinity"); past
        # the number of robots no simple path exists, so the cycle learns it has no path.
        my_hops = 1 + min(hops)
        share = SharedState(
            self.robot, step, sample.t_s, z, v, out.u_shared, out.S, my_hops if my_hops <= self.max_hops else NO_PATH
        )
        ages = {j: age for j, (_, age) in usable.items()}
        return ControlStep(command, share, out.u, out.S.copy(), out.rho.copy(), out, e, ages)

    def _brake(
        self,
        step: int,
        now: float,
        sample: SensorSample,
        z: np.ndarray,
        v: np.ndarray,
        usable: dict[int, tuple[SharedState, float]],
    ) -> ControlStep:
        """No usable path to the leader: bring the robot to a controlled stop (u = -k v, |u| capped)."""
        s = self.settings
        if self.started and not self.stopped:
            self.stopped = True
            self.safe_stops += 1
            add_event(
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
        command = actuate(self.robot, step, now, sample.state, u, self.params, self.command_mode, self.h).command
        # In its very first share a follower announces its distance in the graph, so the team starts
        # together instead of one hop at a time; after that, no path means NO_PATH (a silent leader is
        # noticed downstream within two control periods).
        hops = self.graph_hops if not (self.started or self.announced) else NO_PATH
        if self.schedule.shares_at(self.schedule.tick_of(step)):  # only a share that is sent counts
            self.announced = True
        share = SharedState(self.robot, step, sample.t_s, z, v, u, _ZERO2, hops)
        ages = {j: age for j, (_, age) in usable.items()}
        return ControlStep(command, share, u, ages_s=ages)

    def diagnostics(self) -> dict[str, Any]:
        return {
            "waiting_steps": self.waiting_steps,
            "stopped_steps": self.stopped_steps,
            "safe_stops": self.safe_stops,
            "saturated_steps": self.saturated_steps,
            "command": self.command_mode,
            "limited_steps": dict(self.limited_steps),
            "stale_used": {str(j): n for j, n in self.stale_used.items()},
            "unused_inputs": {str(j): n for j, n in self.unused.items()},
            "out_of_order": self.out_of_order,
            "links": self.injector.counters(),
            "events": self.events[-EVENTS_KEPT:],
        }
