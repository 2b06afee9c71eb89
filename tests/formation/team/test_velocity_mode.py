"""The emulator's velocity mode (a base with a first-order speed loop and limits) and the agents that
command it: set-points tracked on yaw as on speed, limits held, the agents' prediction exact, the
laws told when their demand was cut."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.controllers import make_law
from formation.fractional import GrunwaldLetnikov
from formation.messages import WheelCommand
from formation.simulation import simulate
from formation.team import PlantCore
from formation.velocity_command import velocity_command


def _plant(name: str, disturbance: float | None = None) -> tuple[PlantCore, scenario_mod.Scenario]:
    s = scenario_mod.load(name)
    if disturbance is not None:
        robot = dataclasses.replace(s.robot, disturbance_bound=disturbance)
        s = dataclasses.replace(
            s,
            robot=robot,
            leader=dataclasses.replace(s.leader, params=robot),
            followers=tuple(dataclasses.replace(f, params=robot) for f in s.followers),
        )
    return PlantCore(s), s


def _hold(plant: PlantCore, robot: int, v: float, w: float, steps: int) -> np.ndarray:
    """Hold a velocity set-point (re-sent every step, so no watchdog); the (v, omega) of every step."""
    k = plant.robots.index(robot)
    out = []
    for _ in range(steps):
        plant.receive_command(WheelCommand(robot, plant.step, plant.t_s, np.zeros(2), "velocity", (v, w)))
        plant.advance(1)
        out.append(plant.states[k, 3:5].copy())
    return np.array(out)


@pytest.mark.parametrize("name", ["paper-100hz", "turtlebot3"])
def test_a_yaw_rate_set_point_settles_as_well_as_a_speed_set_point(name):
    """0.5 rad/s settles at 0.5 within 1 % (it was 0.55 +- 0.38 rad/s with the paper's disturbance)."""
    plant, s = _plant(name)
    hz = s.rates.physics_hz
    yaw = _hold(plant, 1, 0.0, 0.5, 4 * hz)[-2 * hz :, 1]  # the last 2 s
    assert abs(yaw.mean() - 0.5) < 0.005
    plant, _ = _plant(name)
    speed = _hold(plant, 1, 0.1, 0.0, 4 * hz)[-2 * hz :, 0]
    assert abs(speed.mean() - 0.1) < 0.001
    plant, _ = _plant(name, disturbance=0.0)  # without the disturbance: every sample, after 5 tau
    yaw = _hold(plant, 1, 0.0, 0.5, 4 * hz)[-2 * hz :, 1]
    assert np.abs(yaw - 0.5).max() < 0.005


def _one_step_of_disturbance(s) -> tuple[float, float, float]:
    """The yaw-rate and speed scatter of a velocity-commanded robot, rad/s and m/s: its disturbance
    acting for one physics step h (the servo is deadbeat). Yaw: h (dz + d (cos dy - sin dx)) / (I - m d^2),
    at most h b (1 + d sqrt 2) / (I - m d^2); its standard deviation h b sqrt((1 + d^2) / 3) / (I - m d^2)
    (dx, dy, dz uniform in +-b). Speed: at most h b sqrt 2 / m."""
    p, h = s.robot, 1.0 / s.rates.physics_hz
    b, d, yaw_inertia = p.disturbance_bound, p.head_offset_m, p.inertia_kgm2 - p.mass_kg * p.head_offset_m**2
    yaw_max = h * b * (1 + d * math.sqrt(2)) / yaw_inertia
    yaw_std = h * b * math.sqrt((1 + d * d) / 3) / yaw_inertia
    return yaw_max, yaw_std, h * b * math.sqrt(2) / p.mass_kg


@pytest.mark.parametrize(
    "name, yaw_std_radps", [("paper-100hz", 0.12), ("turtlebot3", 0.0027)], ids=["paper", "turtlebot3"]
)
def test_a_yaw_rate_set_point_scatters_by_one_physics_step_of_disturbance(name, yaw_std_radps):
    """With the disturbance on, every sample of a held 0.5 rad/s set-point is within one physics step of
    the disturbance (the paper's 32 g robot: +-0.22 rad/s, std 0.12; a TurtleBot3: +-0.005, std 0.003)."""
    plant, s = _plant(name)
    hz = s.rates.physics_hz
    yaw_max, yaw_std, speed_max = _one_step_of_disturbance(s)
    assert yaw_std == pytest.approx(yaw_std_radps, rel=0.05)
    yaw = _hold(plant, 1, 0.0, 0.5, 4 * hz)[-2 * hz :, 1]  # the last 2 s
    assert np.abs(yaw - 0.5).max() <= yaw_max * (1 + 1e-3)
    assert np.abs(yaw - 0.5).max() > 0.9 * yaw_max  # and it reaches that: the disturbance is all of it
    assert (yaw - 0.5).std() == pytest.approx(yaw_std, rel=0.1)
    plant, _ = _plant(name)
    speed = _hold(plant, 1, 0.1, 0.0, 4 * hz)[-2 * hz :, 0]
    assert np.abs(speed - 0.1).max() <= speed_max * (1 + 1e-3)


def test_the_speed_loop_is_a_first_order_lag_with_its_time_constant():
    plant, s = _plant("turtlebot3", disturbance=0.0)
    tau = s.robot.speed_loop_time_constant_s
    n = int(round(tau * s.rates.physics_hz))
    v = _hold(plant, 1, 0.05, 0.0, n)[:, 0]  # small step: the acceleration limit does not bind
    assert v[-1] == pytest.approx(0.05 * (1 - math.exp(-1)), rel=1e-9)


def test_the_base_holds_its_acceleration_speed_and_wheel_limits():
    plant, s = _plant("turtlebot3", disturbance=0.0)
    p, h = s.robot, 1.0 / s.rates.physics_hz
    vw = np.concatenate(
        [_hold(plant, 1, 0.0, 5.0, 500), _hold(plant, 1, 1.0, 0.0, 500), _hold(plant, 1, -1.0, -5.0, 500)]
    )
    acc = np.abs(np.diff(vw, axis=0)) / h
    assert acc[:, 0].max() <= p.max_linear_accel_mps2 * (1 + 1e-6)
    assert acc[:, 1].max() <= p.max_yaw_accel_radps2 * (1 + 1e-6)
    assert np.abs(vw[:, 0]).max() <= p.max_speed_mps * (1 + 1e-9)
    assert np.abs(vw[:, 1]).max() <= p.max_yaw_rate_radps * (1 + 1e-9)
    rim = np.abs(vw[:, 0]) + np.abs(vw[:, 1]) * p.half_width_m
    assert rim.max() <= p.max_wheel_speed_mps * (1 + 1e-9)
    assert rim.max() == pytest.approx(p.max_wheel_speed_mps)  # and the limit is reached


def test_the_agents_prediction_is_what_the_base_does():
    """Over one control period the base moves by the u_applied velocity_command predicted."""
    plant, s = _plant("turtlebot3", disturbance=0.0)
    h = 1.0 / s.rates.control_hz
    steps = s.rates.steps(s.rates.control_hz)
    _hold(plant, 1, 0.1, 0.4, 200)  # moving and turning
    for u in (np.array([0.2, -0.1]), np.array([5.0, 3.0])):  # within the limits, then far beyond
        state = plant.states[0].copy()
        vc = velocity_command(state, u, s.robot, h)
        before = state[3:5].copy()
        after = _hold(plant, 1, vc.v_mps, vc.omega_radps, steps)[-1]
        c, sn = math.cos(state[2]), math.sin(state[2])
        d = s.robot.head_offset_m
        along = c * vc.u_applied[0] + sn * vc.u_applied[1] + d * state[4] ** 2
        across = -sn * vc.u_applied[0] + c * vc.u_applied[1] - state[4] * state[3]
        np.testing.assert_allclose((after - before) / h, [along, across / d], rtol=1e-6, atol=1e-9)


def test_adfoftsmc_does_not_wind_up_when_its_demand_is_cut():
    s = scenario_mod.load("turtlebot3")
    h = 1.0 / s.rates.control_hz
    cut = make_law("adfoftsmc", s.gains["adfoftsmc"], 1.0, h)
    free = make_law("adfoftsmc", s.gains["adfoftsmc"], 1.0, h)
    e, edot = np.array([1.0, -0.5]), np.zeros(2)
    for _ in range(30):
        before = cut.rho.copy()
        out = cut.step(e, edot, np.zeros(2), np.zeros(2))
        cut.actuator_limited(np.clip(out.u, -0.1, 0.1))
        assert (cut.rho <= before + 1e-15).all()  # no growth while cut
        free.step(e, edot, np.zeros(2), np.zeros(2))
    assert (free.rho > cut.rho + 0.1).all()  # without the hook the gains grow


def test_the_back_calculated_memory_gives_the_applied_u():
    """After actuator_limited, the RL memory is that of the w sequence the applied u corresponds to."""
    s = scenario_mod.load("turtlebot3")
    g = s.gains["adfoftsmc"]
    h = 1.0 / s.rates.control_hz
    law = make_law("adfoftsmc", g, 1.0, h)
    reference = GrunwaldLetnikov(1.0 - g.order, h, channels=2)
    rng = np.random.default_rng(5)
    for _ in range(25):
        e, edot = rng.uniform(-1, 1, 2), rng.uniform(-0.2, 0.2, 2)
        out = law.step(e, edot, np.zeros(2), np.zeros(2))
        applied = np.clip(out.u, -0.2, 0.2)
        law.actuator_limited(applied)
        # the w the applied u corresponds to at this step, given the (corrected) past
        past = reference.step(np.zeros(2))  # D of the past alone (the newest sample 0)
        w_applied = (-law.kappa * applied - past) * h ** (1.0 - g.order)
        reference._sum._history.newest_first()[:, 0] = w_applied
        np.testing.assert_allclose(
            law._rl._sum._history.newest_first(), reference._sum._history.newest_first(), rtol=1e-9, atol=1e-12
        )


def test_velocity_commanded_followers_converge_and_share_what_they_do():
    s = scenario_mod.load("turtlebot3").with_overrides(duration_s=4.0)
    rec = simulate(s)
    assert rec.E[-1] < rec.E[0]
    agents = {k: v for k, v in rec.extra["faults"].items() if k.startswith("agent-")}
    assert all(d["command"] == "velocity" for d in agents.values())
    assert sum(sum(d["limited_steps"].values()) for d in agents.values()) > 0  # the start-up transient is cut
