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
The loop walks :meth:`Schedule.instants`, as the plant emulator's lockstep loop does.
"""

from __future__ import annotations

from collections.abc import Callable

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
    record = RunRecord.empty(scenario)

    sched = Schedule.of(scenario)
    report_every = max(1, sched.ticks // 50)
    for instant in sched.instants():
        plant.advance(instant.step - plant.step)
        if instant.sensor:
            if "diverged_at_s" not in record.extra and plant.diverged():
                # the indices will be inf/NaN; say when and who, so a sweep row explains itself
                record.extra["diverged_at_s"] = plant.t_s
                record.extra["diverged_robots"] = plant.diverged()
            for r, c in controllers.items():
                c.receive_sensor(plant.sample(r))
            record.add_ground_truth(plant.t_s, plant.states)
        if instant.control:
            tick = instant.tick
            lead = leader.step(instant.step)
            plant.receive_command(lead.command)
            steps = []
            for f in followers.values():
                out = f.step(instant.step)
                plant.receive_command(out.command)
                steps.append(out)
            # shares of the last tick would reach nobody's control step: the networked run drops them too
            if sched.share_delivered(tick):
                for out in (lead, *steps):
                    for i in listeners[out.share.robot]:
                        followers[i].receive_share(out.share)
            record.add_control_steps(plant.t_s, plant.tau, steps)
            if progress is not None and (tick + 1) % report_every == 0:
                progress(plant.t_s, scenario.duration_s)
    plant.advance(sched.total_steps - plant.step)
    if progress is not None:
        progress(scenario.duration_s, scenario.duration_s)
    record.extra["faults"] = {
        "plant": plant.diagnostics(),
        "leader": leader.diagnostics(),
        **{f"agent-{r}": f.diagnostics() for r, f in followers.items()},
    }
    return record.finish()
