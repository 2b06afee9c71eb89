"""PlantCore braking: the watchdog and a halt bring a robot to rest and hold it against the disturbance."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.faults import parse_network
from formation.messages import WheelCommand
from formation.robot import head_velocity, torques_for_acceleration
from formation.team import PlantCore


def paper100(**kw):
    return scenario_mod.load("paper-100hz").with_overrides(**kw)


def head_speed(plant: PlantCore, robot: int) -> float:
    k = plant.robots.index(robot)
    return math.hypot(*head_velocity(plant.states[k], plant.scenario.params(robot).head_offset_m))


def drive(plant: PlantCore, robot: int, seconds: float, accel: float = 1.0) -> None:
    """Command robot ``robot`` every 10 ms to accelerate its head point along its heading."""
    k = plant.robots.index(robot)
    p = plant.scenario.params(robot)
    per = plant.physics_hz // 100
    for _ in range(int(seconds * 100)):
        state = plant.states[k]
        u = accel * np.array([math.cos(state[2]), math.sin(state[2])])
        plant.receive_command(WheelCommand(robot, plant.step, plant.t_s, torques_for_acceleration(state, u, p)))
        plant.advance(per)


def test_the_watchdog_brakes_a_torque_commanded_robot_to_rest_and_holds_it():
    s = paper100()
    plant = PlantCore(s)
    drive(plant, 1, 0.3)  # about 0.3 m/s
    v0 = head_speed(plant, 1)
    assert v0 > 0.2
    timeout_s = s.plant.command_timeout_ms / 1000.0
    decel = s.plant.brake_decel_mps2
    # silence: the watchdog trips after the timeout and brakes at (at most) the deceleration limit
    plant.advance(int((timeout_s + v0 / decel + 0.3) * plant.physics_hz))
    assert plant.watchdog_trips[1] == 1
    assert head_speed(plant, 1) < 0.05
    # and it stays at rest under the disturbance (5 s more, checked every 10 ms)
    speeds, yaw_rates = [], []
    k = plant.robots.index(1)
    for _ in range(500):
        plant.advance(10)
        speeds.append(head_speed(plant, 1))
        yaw_rates.append(abs(plant.states[k, 4]))
    assert max(speeds) < 0.08 and np.mean(speeds) < 0.03
    assert max(yaw_rates) < 2.0  # coasting with zero torques, the yaw disturbance spins it up without bound


def test_zero_torques_would_not_hold_the_robot():
    """The contrast the braking exists for: a robot left at zero torque drifts and spins."""
    s = paper100()
    plant = PlantCore(s)
    k = plant.robots.index(1)
    for _ in range(500):  # 5 s, zero torques re-commanded every 10 ms (the watchdog never trips)
        plant.receive_command(WheelCommand(1, plant.step, plant.t_s, np.zeros(2)))
        plant.advance(10)
    assert plant.watchdog_trips[1] == 0
    assert abs(plant.states[k, 4]) > 2.0 or head_speed(plant, 1) > 0.08


def test_braking_respects_the_torque_limit():
    s = paper100()
    limit = 0.004
    params = dataclasses.replace(s.robot, max_torque_Nm=limit)
    s = dataclasses.replace(
        s, followers=tuple(dataclasses.replace(f, params=params) if f.id == 1 else f for f in s.followers)
    )
    plant = PlantCore(s)
    drive(plant, 1, 0.3)
    plant.halt("test")
    k = plant.robots.index(1)
    for _ in range(200):
        plant.advance(5)
        assert np.all(np.abs(plant.tau[k]) <= limit + 1e-15)


def test_a_halt_brakes_every_robot_and_ignores_later_commands():
    s = paper100()
    plant = PlantCore(s)
    for r in s.robot_ids:
        drive(plant, r, 0.05)
    drive(plant, 1, 0.25)
    plant.halt("stop from launcher: end")
    drive(plant, 1, 0.5)  # commands after the halt: counted, ignored
    assert plant.commands_after_halt == 50
    plant.advance(2 * plant.physics_hz)
    assert plant.at_rest_s is not None and plant.at_rest_s - plant.halted_at_s < 1.0
    assert all(head_speed(plant, r) < 0.05 for r in s.robot_ids)
    d = plant.diagnostics()
    assert d["halted"] == "stop from launcher: end" and d["commands_after_halt"] == 50


def test_a_command_after_a_long_silence_is_not_refused_as_from_the_future():
    s = paper100()
    s = dataclasses.replace(s, network=parse_network({"actuation": {"delay_ms": 1.0}}, "test", s.robot_ids))
    plant = PlantCore(s)
    plant.receive_command(WheelCommand(1, 0, 0.0, np.zeros(2)))
    plant.advance(8 * plant.physics_hz)  # 8 s of silence: more than the injector's 5 s future tolerance
    before = plant.commands_applied[1]
    plant.receive_command(WheelCommand(1, plant.step, plant.t_s, np.zeros(2)))
    plant.advance(10)
    assert plant.commands_applied[1] == before + 1
    assert plant.injector.counters()["actuation:1->1"].get("dropped_future", 0) == 0


@pytest.mark.parametrize("bad", [np.nan, 1e3])
def test_a_state_beyond_the_wire_ranges_counts_as_diverged(bad):
    plant = PlantCore(paper100())
    plant.states[0, 3] = bad  # a speed of NaN or 1000 m/s cannot be sent
    assert plant.diverged() == [plant.robots[0]]
