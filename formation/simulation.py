"""The in-process reference simulation: the whole team in one process, same information pattern
as the networked system.

Per control period (``1/control_hz``): every robot's controller reads its own latest sensor sample
and the latest shared state of each robot it hears from, as received one control period earlier
(shares published at tick k are used from tick k+1); it computes wheel torques, which the plant
holds (zero-order hold) while it integrates ``physics_hz`` steps. Ground truth is recorded at the
sensor rate; E(t) and the indices are computed from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .formation_error import FormationGeometry
from .messages import SharedState
from .results import RunRecord
from .scenario import Scenario
from .schedule import Schedule
from .team import FollowerCore, LeaderCore, PlantCore

Progress = Callable[[float, float], None]  # (simulated seconds done, total)


@dataclass
class _Mailbox:
    """Shared states in flight: what is published at one control tick is visible from the next."""

    visible: dict[int, SharedState]
    pending: dict[int, SharedState]

    def publish(self, share: SharedState) -> None:
        self.pending[share.robot] = share

    def deliver(self) -> None:
        self.visible.update(self.pending)
        self.pending.clear()


def simulate(scenario: Scenario, progress: Progress | None = None) -> RunRecord:
    """Run ``scenario`` (its controller, duration and seed) in-process; return the full record."""
    plant = PlantCore(scenario)
    leader = LeaderCore(scenario)
    followers = [FollowerCore(scenario, f.id) for f in scenario.followers]
    geometry = FormationGeometry(scenario)
    record = RunRecord.empty(scenario)
    mailbox = _Mailbox({}, {})

    sched = Schedule.of(scenario)
    sensor_steps, control_steps, total = sched.sensor_steps, sched.control_steps, sched.total_steps
    latest = {r: plant.sample(r) for r in scenario.robot_ids}
    next_sensor = next_control = 0
    tick = 0
    report_every = max(1, scenario.control_ticks // 50)
    while plant.step < total:
        if plant.step == next_sensor:
            latest = {r: plant.sample(r) for r in scenario.robot_ids}
            record.add_ground_truth(plant.t_s, plant.states, geometry.errors(plant.states[:, :2]))
            next_sensor += sensor_steps
        if plant.step == next_control:
            mailbox.deliver()
            command, share, _ = leader.step(latest[leader.robot])
            torques = {leader.robot: plant.set_torques(leader.robot, command.tau)}
            shares = [share]
            steps = []
            for f in followers:
                out = f.step(latest[f.robot], mailbox.visible)
                torques[f.robot] = plant.set_torques(f.robot, out.command.tau)
                shares.append(out.share)
                steps.append(out)
            if sched.shares_at(tick):
                for s in shares:
                    mailbox.publish(s)
            record.add_control(plant.t_s, [torques[r] for r in scenario.robot_ids], steps)
            next_control += control_steps
            tick += 1
            if progress is not None and tick % report_every == 0:
                progress(plant.t_s, scenario.duration_s)
        plant.advance(min(next_sensor, next_control, total) - plant.step)
    if progress is not None:
        progress(scenario.duration_s, scenario.duration_s)
    return record.finish()
