"""The velocity-command conversion: head-point kinematics, the inverted speed-loop lag, the limits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.robot import RobotParams, derivative, torques_for_acceleration
from formation.velocity_command import (
    body_acceleration,
    head_acceleration,
    lag_increment,
    lag_setpoint_gap,
    velocity_command,
)

TB3 = scenario_mod.load("turtlebot3").robot
FREE = dataclasses.replace(
    TB3,
    max_speed_mps=math.inf,
    max_yaw_rate_radps=math.inf,
    max_wheel_speed_mps=math.inf,
    max_linear_accel_mps2=math.inf,
    max_yaw_accel_radps2=math.inf,
)


def test_body_accelerations_are_those_of_the_torque_model():
    rng = np.random.default_rng(3)
    p = RobotParams()
    for _ in range(20):
        state = np.array([0.1, -0.2, rng.uniform(-3, 3), rng.uniform(-0.3, 0.3), rng.uniform(-2, 2)])
        u = rng.uniform(-2, 2, size=2)
        tau = torques_for_acceleration(state, u, p)
        dx = derivative(state, tau, np.zeros(3), p)
        a_v, a_w = body_acceleration(state, u, p.head_offset_m)
        assert a_v == pytest.approx(dx[3], rel=1e-9, abs=1e-12)
        assert a_w == pytest.approx(dx[4], rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(head_acceleration(state, a_v, a_w, p.head_offset_m), u, atol=1e-12)


@pytest.mark.parametrize("tau", [0.0, 0.01, 0.05, 0.3])
@pytest.mark.parametrize("accel", [0.5, 2.5, math.inf])
def test_the_set_point_gap_inverts_the_lag(tau, accel):
    h = 0.02
    top = accel * h if math.isfinite(accel) else 0.5
    for increment in np.linspace(-top, top, 41):
        gap = lag_setpoint_gap(increment, tau, accel, h)
        assert lag_increment(gap, tau, accel, h) == pytest.approx(increment, abs=1e-12)


def test_the_set_point_leads_the_velocity_by_the_lag():
    """Without a binding limit the set-point is ahead by h / (1 - exp(-h/tau)) a (about (tau + h/2) a)."""
    h, tau = 0.02, FREE.speed_loop_time_constant_s
    state = np.array([0.0, 0.0, 0.3, 0.1, 0.5])
    u = np.array([0.05, 0.02])
    vc = velocity_command(state, u, FREE, h)
    a_v, a_w = body_acceleration(state, u, FREE.head_offset_m)
    lead = h / -math.expm1(-h / tau)
    assert lead == pytest.approx(tau + h / 2, rel=0.02)
    assert vc.v_mps == pytest.approx(0.1 + lead * a_v) and vc.omega_radps == pytest.approx(0.5 + lead * a_w)
    assert vc.limited == () and vc.u_applied.tolist() == u.tolist()


def test_a_large_demand_gets_the_limits_and_says_which():
    h = 0.02
    state = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    vc = velocity_command(state, np.array([10.0, 10.0]), TB3, h)  # forward and sideways, far too much
    assert "linear_accel" in vc.limited and "yaw_accel" in vc.limited
    a_v, a_w = body_acceleration(state, vc.u_applied, TB3.head_offset_m)
    assert abs(a_w) == pytest.approx(TB3.max_yaw_accel_radps2, rel=1e-6)
    assert abs(vc.v_mps) <= TB3.max_speed_mps and abs(vc.omega_radps) <= TB3.max_yaw_rate_radps
    assert abs(vc.v_mps) + abs(vc.omega_radps) * TB3.half_width_m <= TB3.max_wheel_speed_mps + 1e-12
    # a robot at its top speed asked to go faster still turns
    fast = np.array([0.0, 0.0, 0.0, TB3.max_speed_mps * 0.9, 0.0])
    vc = velocity_command(fast, np.array([1.0, 0.1]), TB3, h)
    assert vc.omega_radps > 0.0 and abs(vc.v_mps) <= TB3.max_speed_mps
