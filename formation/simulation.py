"""The in-process reference simulation: the whole team in one process, same information pattern
as the networked system.

Every sensor instant, each robot's controller receives its own robot's sample. Every control
period (``1/control_hz``) each controller steps on what has been delivered to it, sends its
command to the plant and (at ``share_hz``) its shared state to the robots that hear it. Shares
made at tick k are received after every controller has stepped, so they are used from tick k+1:
neighbour data is one control period old at best, as over a network. The network's faults are
applied inside each receiver (:class:`~formation.faults.FaultInjector`), exactly as in the
networked processes. The plant holds each command (zero-order hold) while it integrates
``physics_hz`` steps. Ground truth is recorded at the sensor rate; E(t) and the indices come from it.
"""

from __future__ import annotations

from collections.abc import Callable

from .formation_error import FormationGeometry
from .results import RunRecord
from .scenario import Scenario
from .schedule import Schedule
from .team import FollowerCore, LeaderCore, PlantCore

Progress = Callable[[float, float], None]  # (simulated seconds done, total)


def simulate(scenario: Scenario, progress: Progress | None = None) -> RunRecord:
    """Run ``scenario`` (its controller, duration and seed) in-process; return the full record."""
    plant = PlantCore(scenario)
    leader = LeaderCore(scenario)
    followers = {f.id: FollowerCore(scenario, f.id) for f in scenario.followers}
    controllers = {leader.robot: leader, **followers}
    listeners = {r: scenario.graph.listeners(r) for r in scenario.robot_ids}
    geometry = FormationGeometry(scenario)
    record = RunRecord.empty(scenario)

    sched = Schedule.of(scenario)
    sensor_steps, control_steps, total = sched.sensor_steps, sched.control_steps, sched.total_steps
    next_sensor = next_control = 0
    tick = 0
    report_every = max(1, scenario.control_ticks // 50)
    while plant.step < total:
        if plant.step == next_sensor:
            if "diverged_at_s" not in record.extra and plant.diverged():
                # the indices will be inf/NaN; say when and who, so a sweep row explains itself
                record.extra["diverged_at_s"] = plant.t_s
                record.extra["diverged_robots"] = plant.diverged()
            for r, c in controllers.items():
                c.receive_sensor(plant.sample(r))
            record.add_ground_truth(plant.t_s, plant.states, geometry.errors(plant.states[:, :2]))
            next_sensor += sensor_steps
        if plant.step == next_control:
            step = plant.step
            command, lshare, _ = leader.step(step)
            plant.receive_command(command)
            shares = [lshare]
            steps = []
            for f in followers.values():
                out = f.step(step)
                plant.receive_command(out.command)
                shares.append(out.share)
                steps.append(out)
            # shares of the last tick would reach nobody's control step: the networked run drops them too
            if sched.shares_at(tick) and tick < sched.ticks - 1:
                for s in shares:
                    for i in listeners[s.robot]:
                        followers[i].receive_share(s)
            record.add_control(plant.t_s, plant.tau, steps)
            next_control += control_steps
            tick += 1
            if progress is not None and tick % report_every == 0:
                progress(plant.t_s, scenario.duration_s)
        plant.advance(min(next_sensor, next_control, total) - plant.step)
    if progress is not None:
        progress(scenario.duration_s, scenario.duration_s)
    record.extra["faults"] = {
        "plant": plant.diagnostics(),
        "leader": leader.diagnostics(),
        **{f"agent-{r}": f.diagnostics() for r, f in followers.items()},
    }
    return record.finish()
