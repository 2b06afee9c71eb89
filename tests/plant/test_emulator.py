"""The emulator's loops without Zenoh: the schedule's samples out, commands in, bad ones counted."""

from __future__ import annotations

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.errors import BadInput, PlantDiverged
from formation.messages import WheelCommand
from formation.net import wire
from formation.net.inbox import Kind
from formation.options import ProcessOptions
from formation.plant.emulator import PlantProcess
from formation.schedule import Schedule
from formation.team import PlantCore
from tests.fakes import FakeShell, arrival


@pytest.fixture(scope="module")
def s():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=0.1)


class Answering:
    """An inbox that answers each wait with a fixed torque command of every robot for the plant's step."""

    def __init__(self, s, tau):
        self.s, self.tau, self.plant = s, np.asarray(tau, float), None

    def drain(self, timeout, want=1):
        step = self.plant.core.step
        t = step / self.s.rates.physics_hz
        return [
            arrival(Kind.CMD, wire.command_fields(WheelCommand(r, step, t, self.tau)), sender=r)
            for r in self.s.robot_ids
        ]


def test_lockstep_publishes_every_scheduled_sample_and_applies_the_commands(s, tmp_path):
    shell = FakeShell(s, "plant")
    shell.options = ProcessOptions(clock="lockstep", out=tmp_path)
    plant = PlantProcess(shell, None, tmp_path / "gt.npz")
    shell.inbox = inbox = Answering(s, [0.01, -0.01])
    inbox.plant = plant
    plant.run_lockstep()
    sched = Schedule.of(s)
    sensors = shell.bus.of_type("sensor")
    assert len(sensors) == sched.sensor_samples * len(s.robot_ids)
    assert sorted({m["step"] for m in sensors}) == list(sched.sensor_instants())
    assert shell.bus.of_type("clock") == []  # a sample at every tick: the samples are the clock
    # the same physics in-process, with the same commands at every tick
    ref = PlantCore(s)
    for _, step in sched.control_ticks():
        ref.advance(step - ref.step)
        for r in s.robot_ids:
            ref.receive_command(WheelCommand(r, step, step / 1000, np.array([0.01, -0.01])))
    ref.advance(sched.total_steps - ref.step)
    assert plant.core.step == sched.total_steps
    np.testing.assert_array_equal(plant.core.states, ref.states)
    plant.save(None)
    with np.load(tmp_path / "gt.npz") as gt:
        assert gt["states"].shape == (sched.sensor_samples, len(s.robot_ids), 5)
    d = plant.diagnostics()
    assert d["commands_applied"] == {str(r): sched.ticks for r in s.robot_ids}
    assert (tmp_path / "diag" / "plant.json").exists()


def test_commands_for_another_robot_or_from_the_future_are_counted_not_applied(s):
    shell = FakeShell(s, "plant")
    plant = PlantProcess(shell, None, None)
    # another robot's command on robot 3's key is refused by the bus's admission, before the inbox
    cmd = wire.command_fields(WheelCommand(2, 0, 0.0, np.ones(2)))
    with pytest.raises(wire.WireError) as info:
        shell.bus.admission.check("formation/test/robot/3/cmd", "cmd", wire.Envelope("cmd", "agent/3", 1, 0.0), cmd)
    assert info.value.reason == wire.Reason.WRONG_ROBOT and info.value.sender == "agent/3"
    # a command beyond the plant's own step: admission refuses it in lockstep, the plant in any clock
    future = wire.command_fields(WheelCommand(3, 50, 0.05, np.ones(2)))
    with pytest.raises(wire.WireError) as info:
        shell.bus.admission.check("formation/test/robot/3/cmd", "cmd", wire.Envelope("cmd", "agent/3", 1, 0.0), future)
    assert info.value.reason == wire.Reason.FUTURE_STEP
    assert plant._receive(arrival(Kind.CMD, future, sender=3)) is None
    assert shell.bus.rejected == {"future_step": 1}
    assert plant._receive(arrival(Kind.CMD, wire.command_fields(WheelCommand(3, 0, 0.0, np.ones(2))), sender=3)) == 3
    assert plant.core.commands_applied[3] == 1 and plant.core.commands_applied[2] == 0


def test_a_diverged_state_stops_the_plant_naming_the_robot(s):
    shell = FakeShell(s, "plant")
    plant = PlantProcess(shell, None, None)
    plant.core.states[plant.core.robots.index(4), 0] = np.nan
    with pytest.raises(PlantDiverged, match=r"robot\(s\) 4 "):
        plant._publish_samples()


def test_lockstep_refuses_a_plant_of_some_robots(s):
    with pytest.raises(BadInput, match="lockstep needs one plant"):
        PlantProcess(FakeShell(s, "plant/3-4"), (3, 4), None)
    PlantProcess(FakeShell(s, "plant/3-4", clock="wall"), (3, 4), None)  # wall clock: fine


def test_the_ground_truth_is_spooled_and_written_as_before(s, tmp_path):
    """ground_truth.npz: the time and true states of every published instant (what the plant kept in
    lists before), through spool files under OUT/.spool that are gone after the save."""
    shell = FakeShell(s, "plant")
    shell.options = ProcessOptions(clock="lockstep", out=tmp_path)
    plant = PlantProcess(shell, None, tmp_path / "ground_truth.npz")
    assert plant.spool is not None and plant.spool.parent == tmp_path / ".spool"
    shell.inbox = inbox = Answering(s, [0.02, -0.01])
    inbox.plant = plant
    plant.run_lockstep()
    assert any(plant.spool.iterdir())  # the rows are in files during the run
    plant.save(None)
    sched, ref = Schedule.of(s), PlantCore(s)
    t_ref, states_ref = [], []
    for instant in sched.instants():  # the lockstep loop's order: advance, sample, then the tick's commands
        ref.advance(instant.step - ref.step)
        if instant.sensor:
            t_ref.append(ref.t_s)
            states_ref.append(ref.states.copy())
        if instant.control:
            for r in s.robot_ids:
                ref.receive_command(WheelCommand(r, ref.step, ref.t_s, np.array([0.02, -0.01])))
    with np.load(tmp_path / "ground_truth.npz") as gt:
        assert sorted(gt.files) == ["robot_ids", "states", "time"]
        assert gt["time"].dtype == gt["states"].dtype == np.float64
        np.testing.assert_array_equal(gt["time"], np.array(t_ref))
        np.testing.assert_array_equal(gt["states"], np.array(states_ref))
        np.testing.assert_array_equal(gt["robot_ids"], np.array(s.robot_ids))
    assert not (tmp_path / ".spool").exists()
